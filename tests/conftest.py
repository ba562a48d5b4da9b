import os
import pathlib

import numpy as np
import pandas as pd
import pytest

from ucr3core import PARAM_NAMES, Geometry, Workspace

DATA = pathlib.Path(__file__).parent / "data"


@pytest.fixture
def small(tmp_path):
    """The experiment file of the small tolerance campaign (4 runs: two eta, two scales) in the
    test's folder (:data:`tests.factory.TOLERANCE`)."""
    from tests.factory import TOLERANCE, write

    return write(tmp_path, TOLERANCE.format(name="small", extra=""))


def reference_name(name):
    """Column of the reference CSV for a parameter name (``a1_x`` -> ``dE_a_x1``)."""
    if name[0] in "aA" and "_" in name:
        return f"dE_{name[0]}_{name[-1]}{name[1]}"
    return f"dE_{name}"


@pytest.fixture(scope="session", autouse=True)
def viewers_of_the_session(tmp_path_factory):
    """The rerun viewers a test starts (``ucr3 replay`` starts one) are recorded in a state folder
    of the session's own, not the user's, and every one still running is ended, its whole
    process group, when the session ends; a test that looks at its viewers sets its own."""
    from pipeline.tracking import viewers

    os.environ["UCR3_STATE_DIR"] = str(tmp_path_factory.mktemp("ucr3-state"))
    try:
        yield
    finally:
        viewers.stop()


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels(tmp_path_factory):
    """On a cold numba cache (a fresh clone) compile the kernels before the first test, in two
    processes at once (:func:`ucr3core.warmup.compile_in_two_processes`, as a campaign does). A
    warm cache costs one look at it.

    Under pytest-xdist each worker runs this fixture: the first to take a lock (a file beside the
    workers' temporary folders, so one per session) compiles, and the others wait for the lock
    (readiness, not a time) and then find the cache warm."""
    import fcntl

    from ucr3core.warmup import compile_in_two_processes, kernels_cached

    if kernels_cached() is False:
        shared = tmp_path_factory.getbasetemp().parent if os.environ.get("PYTEST_XDIST_WORKER") else tmp_path_factory.getbasetemp()
        with open(shared / "numba-compile.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # held by the worker that compiles, until it is done
            if kernels_cached() is False:
                compile_in_two_processes()
    yield


@pytest.fixture(scope="session")
def reference_cases():
    """The independent reference cases of ``shared/reference/forward_kinematics.csv``."""
    frame = pd.read_csv(DATA / "forward_kinematics.csv")
    errors = frame[[reference_name(n) for n in PARAM_NAMES]].to_numpy()
    lengths = frame[["r1", "r2", "r3"]].to_numpy()
    poses = frame[["x_E", "y_E", "z_E", "q0", "q1", "q2", "q3"]].to_numpy()
    return frame["eta"].to_numpy(), errors, lengths, poses


@pytest.fixture(scope="session")
def paper_sample():
    """A 512-point Sobol sample of the default workspace of the paper geometry."""
    return Workspace().sample(Geometry.paper(), 512, rng=0)


def assert_close(actual, desired, rtol=0.0, atol=0.0, what=""):
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol, err_msg=what)


#: A well-conditioned workspace with a wide stroke (moderate and large tilts),
#: where perturbed geometries of a few tolerances still assemble.
