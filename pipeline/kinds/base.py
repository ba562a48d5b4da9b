"""What a run kind is: the :class:`RunKind` protocol, the :class:`Kind` base class
with its defaults, and what a run hands back (:class:`RunOutput`).

Everything that varies from one kind of run to another is an attribute or a
method of its kind object; the rest of the pipeline asks the object (found
by name in :mod:`.registry`) and never branches on the name.
"""

import dataclasses
import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, NoReturn, Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ucr3core import Interval

from ..io.units import MetricRow, Unit
from ..tracking.rerun_merge import Compared
from ..tracking.view import RunView

#: Limits the sections share beside those of :mod:`.constraints` (each kind declares its own beside its section).
ERROR_MM = Interval(-10, 10)  # a fixed or true parameter error, mm

#: How many workspace poses a run's scene shows while it computes.
SCENE_POSES = 64


#: The metadata of a field added to a section after runs of it were made: it is part of a run's
#: identity (its config hash) only when set to other than its default, so that adding it
#: leaves the runs already made complete (:func:`pipeline.config.schema.identity_dict`).
WHEN_SET = {"identity": "when set"}


def default_of(owner: Any, name: str) -> Any:
    """The default of ``name``: a dataclass field of ``owner``, or a parameter of the function ``owner``."""
    if dataclasses.is_dataclass(owner):
        return {f.name: f.default for f in dataclasses.fields(owner)}[name]
    return inspect.signature(owner).parameters[name].default


@dataclass
class RunOutput:
    """What a run computed.

    ``metrics``: flat ``{name: number or str}`` (one table row);
    ``history``: one dict per iteration (``iteration`` first, then scalars or
    arrays); ``arrays``: named arrays kept with the run; ``scene``: the
    geometry and the poses shown while the run computes; ``view``: what the
    recording shows at the end (:class:`~pipeline.tracking.view.RunView`);
    ``files``: further files of the run, ``{name: bytes}``, names of
    :data:`~pipeline.tracking.store.EXTRA_RUN_FILES` (e.g. ``outliers.csv``).
    """

    metrics: dict
    history: list
    arrays: dict = field(default_factory=dict)
    scene: dict = field(default_factory=dict)
    view: RunView | None = None
    files: dict = field(default_factory=dict)


class SectionChecker(Protocol):
    """What a kind's ``check`` asks of the file's checker (:class:`pipeline.config.schema.Checker`,
    which satisfies it): every refusal names the file, the dotted key, the expected and the
    received value."""

    def given(self, key: str) -> bool: ...

    def fail(self, key: str, expected: str, got: Any, cut: bool = True) -> NoReturn: ...

    def number(self, key: str, v: Any, interval: Interval = ..., allow_none: bool = False) -> Any: ...

    def choice(self, key: str, v: Any, choices: Sequence) -> Any: ...

    def pair(self, key: str, v: Any, interval: Interval = ...) -> tuple[float, float]: ...

    def names(self, key: str, v: Any, value_check: Callable[[str, Any], Any]) -> dict: ...

    def file(self, key: str, value: Any, digest: Callable, what: str, readable: str) -> tuple[str, str]: ...


class Observer(Protocol):
    """What a run reports to while it computes (the pipeline passes a RunLogger)."""

    def scene(self, geometry: Any, poses: np.ndarray) -> None: ...

    def record(self, record: dict) -> None: ...


class NullObserver:
    """An :class:`Observer` that keeps nothing (a run computed outside the pipeline)."""

    def scene(self, geometry: Any, poses: np.ndarray) -> None:
        """The geometry and the poses to show with the iterations."""

    def record(self, record: dict) -> None:
        """One iteration record, as soon as it is made."""


S = TypeVar("S")


def section_of(cfg: Any, config: type[S]) -> S:
    """The section of a run's config ``cfg`` (a :class:`~pipeline.config.schema.RunConfig`) whose
    dataclass is ``config``, typed: ``cfg.<section>`` is looked up by name and untyped, so a typo in
    a field would pass mypy unseen. TypeError when the run holds no such section."""
    found = next((v for v in cfg.sections.values() if isinstance(v, config)), None)
    if found is None:
        raise TypeError(f"the run's config holds no {config.__name__} section; it holds {sorted(cfg.sections)}")
    return found


def show_scene(geometry: Any, poses: ArrayLike, observer: Observer | None = None) -> dict:
    """The run's scene (the geometry and its first :data:`SCENE_POSES` poses), shown to ``observer``."""
    scene = {"geometry": geometry, "poses": np.asarray(poses)[:SCENE_POSES]}
    if observer is not None:
        observer.scene(scene["geometry"], scene["poses"])
    return scene


@dataclass(frozen=True)
class Plot:
    """A comparison plot of several metric columns against the compared key:
    ``tag`` names its file (``<kind>_<tag>.png``), ``title`` and ``y`` its title and y axis."""

    tag: str
    title: str
    y: str
    columns: tuple[str, ...]


@runtime_checkable
class RunKind(Protocol):
    """What the pipeline asks of a kind of run (``experiment.kind = <name>``).

    Attributes
    ----------
    name : str
        The value of ``experiment.kind``.
    section : str or None
        The experiment-file table the kind owns (``[tolerance]``), or None.
    config : type or None
        The frozen dataclass of that table; its field defaults are the defaults.
    reads : tuple of str
        The other kinds' sections its runs read (the design kind: ``("tolerance",)``, its
        Monte Carlo checks' sizes); a run holds its own kind's section and these, and no other.
    legacy_identity : bool
        Whether the section's *defaults* are part of every run's identity hash (not of its
        config): True for the first three kinds. Their sections were once in every run, so
        that hashing their defaults keeps the ids of runs made then (:meth:`RunConfig.identity`);
        a new kind's section is part of its own runs only, so adding a kind changes no run id.
    topic : str
        The MCAP topic of its iteration records.
    scene_title : str
        The title of the 3D view of its recording.
    default_metric : str or None
        The metric ``ucr3 compare`` plots first.
    plots : tuple of Plot
        The comparison plots of several series.
    compared : tuple of Compared
        The recorded series a comparison recording overlays.
    columns : tuple of str
        The metrics the results table shows by default.
    metrics : tuple of MetricRow
        The metrics its runs report, one :class:`~pipeline.io.units.MetricRow` row each (name,
        pattern, unit, what it is, why it has no interval when it has none); rows that other
        kinds report too are shared objects (:mod:`pipeline.kinds.metrics`). The units table of
        the docs, the comparisons' units and ``tests/test_units.py`` read every registered kind's.
    units : tuple of (str, Unit)
        The units of its history fields that no metric row names, ``(pattern, Unit)`` matched on
        whole names after its metric rows and before the shared rules of :mod:`pipeline.io.units`.
    named_tables : tuple of str
        The dotted keys of its section's tables whose keys are parameter names
        (``calibration.true_errors``): each ``<table>.<parameter>`` can be swept.
    """

    name: str
    section: str | None
    config: type | None
    reads: tuple[str, ...]
    legacy_identity: bool
    topic: str
    scene_title: str
    default_metric: str | None
    plots: tuple[Plot, ...]
    compared: tuple[Compared, ...]
    columns: tuple[str, ...]
    metrics: tuple[MetricRow, ...]
    units: tuple[tuple[str, Unit], ...]
    named_tables: tuple[str, ...]

    def check(self, check: SectionChecker, values: dict) -> Any:
        """The section's typed object from its values (file values over the defaults);
        ``check`` is the file's :class:`~pipeline.config.schema.Checker`."""

    def check_run(self, cfg: Any) -> tuple[str, str, Any] | None:
        """A costlier check of one run's config when the campaign loads:
        ``(key, expected, why)`` when it cannot run, else None."""

    def uses_workspace(self, cfg: Any) -> bool:
        """Whether a run of this config samples the ``[workspace]``."""

    def run(self, spec: Any, rng: np.random.Generator, observer: Observer | None = None) -> RunOutput:
        """Compute one run (a :class:`~pipeline.config.RunSpec`) with its random stream;
        report each iteration record to ``observer`` as it is made; write nothing."""

    def expected_iterations(self, cfg: Any) -> int:
        """How many iteration records a run of ``cfg`` makes (at most)."""

    def log_record(self, rerun: Any, record: dict, points: np.ndarray | None) -> None:
        """Draw what the kind's recording shows of one record, beyond the ``history/<field>``
        series every record gets (``rerun`` is the run's :class:`~pipeline.tracking.rerun_sink.RerunSink`,
        ``points`` the scene's end-effector positions, mm, or None)."""

    def views(self) -> list:
        """The right column of the recording's layout: rerun blueprint views."""

    def views_for(self, cfg: Any) -> list:
        """The views of a run of ``cfg`` (:meth:`views` unless a kind's runs differ)."""

    def bars_for(self, cfg: Any) -> tuple:
        """The bar charts of a run of ``cfg``, ``(name, title)`` each, drawn with their tables under
        the 3D view (:func:`~pipeline.tracking.blueprints.bar_views`); the run draws each one with
        ``rerun.bars(name, ...)`` or :attr:`~pipeline.tracking.view.RunView.bars`."""

    def report(self, run_dir: Any) -> list[str]:
        """Lines that ``ucr3 show`` prints after a complete run's metrics (from its folder)."""

    def export(self, run_dir: Any, folder: Any, *, force: bool = False) -> list:
        """Write what ``ucr3 show RUN --export DIR`` gives of a complete run into ``folder``;
        the paths written. ValueError, before anything is written, when the kind has nothing
        to export or an output is an existing file that ucr3 did not write (``force``:
        replace it)."""


class Kind:
    """Defaults of a :class:`RunKind`: no section, one iteration, no extra drawing.

    A new kind subclasses this, sets ``name`` and ``topic`` and writes :meth:`run`;
    see ``docs/kinds.md``.
    """

    name: ClassVar[str] = ""
    section: ClassVar[str | None] = None
    config: ClassVar[type | None] = None
    reads: ClassVar[tuple[str, ...]] = ()
    legacy_identity: ClassVar[bool] = False
    topic: ClassVar[str] = ""
    scene_title: ClassVar[str] = "workspace (scene in m)"
    default_metric: ClassVar[str | None] = None
    plots: ClassVar[tuple[Plot, ...]] = ()
    compared: ClassVar[tuple[Compared, ...]] = ()
    columns: ClassVar[tuple[str, ...]] = ()
    metrics: ClassVar[tuple[MetricRow, ...]] = ()
    units: ClassVar[tuple[tuple[str, Unit], ...]] = ()
    named_tables: ClassVar[tuple[str, ...]] = ()
    bars: ClassVar[tuple[tuple[str, str], ...]] = ()

    def check(self, check: SectionChecker, values: dict) -> Any:
        """The section's dataclass from ``values``, unchecked (override to check each key)."""
        return self.config(**values) if self.config is not None else None

    def check_run(self, cfg: Any) -> tuple[str, str, Any] | None:
        return None

    def uses_workspace(self, cfg: Any) -> bool:
        return True

    def run(self, spec: Any, rng: np.random.Generator, observer: Observer | None = None) -> RunOutput:
        raise NotImplementedError(f"the kind {self.name!r} does not say how to run")

    def expected_iterations(self, cfg: Any) -> int:
        return 1

    def log_record(self, rerun: Any, record: dict, points: np.ndarray | None) -> None:
        return None

    def views(self) -> list:
        return []

    def views_for(self, cfg: Any) -> list:
        return self.views()

    def bars_for(self, cfg: Any) -> tuple:
        return self.bars

    def report(self, run_dir: Any) -> list[str]:
        return []

    def export(self, run_dir: Any, folder: Any, *, force: bool = False) -> list:
        raise ValueError(f"The '--export' option: a {self.name} run has nothing to export")

    def __repr__(self) -> str:
        return f"<run kind {self.name!r}>"
