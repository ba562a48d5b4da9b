"""The rerun viewers ucr3 starts (``ucr3 run --live``, ``ucr3 replay``), and how they stop.

A viewer runs in a process group of its own (``start_new_session``): the ``rerun`` command is a
Python wrapper that starts the native viewer as its child, so ending the wrapper alone would leave
the viewer, re-parented to init, holding its ports. Each viewer ucr3 starts is recorded in
``viewers.json`` of ucr3's state folder (``$UCR3_STATE_DIR``, else ``$XDG_STATE_HOME/ucr3``, else
``~/.local/state/ucr3``) with its group leader's PID and its ports; ``ucr3 viewer list`` shows the
live ones and ``ucr3 viewer stop [PID]`` ends their whole groups (SIGTERM, then SIGKILL after 10 s).

Ports: the default gRPC port 9876 (the web viewer's 10090) when free or held by a viewer ucr3
started (which is then reused); any other holder of the port, a viewer ucr3 did not start, is left
alone and free ports are picked instead. A web viewer is announced only once its page answers an
HTTP request, so the URL printed is one that serves.
"""

import contextlib
import json
import os
import pathlib
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from dataclasses import asdict, dataclass

from ..io.files import atomic_path
from .rrd import rerun_executable

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 9876
WEB_OFFSET = 214  # 9876 -> 10090
#: Seconds a viewer has to listen (and its page to answer) after it is started: readiness is polled.
START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 10.0
_STARTED: dict = {}  # pid -> Popen of the viewers this process started (reaped when stopped)


@dataclass(frozen=True)
class Viewer:
    """A viewer ucr3 started: its group leader's ``pid``, its gRPC ``port`` and (a web viewer)
    ``web_port``."""

    pid: int
    port: int
    web_port: int | None
    started: float

    @property
    def url(self) -> str:
        """Where the SDK sends recordings (gRPC)."""
        return f"rerun+http://{LOOPBACK}:{self.port}/proxy"

    @property
    def web_url(self) -> str | None:
        """The page of a web viewer, showing what is sent to it."""
        if self.web_port is None:
            return None
        return f"http://{LOOPBACK}:{self.web_port}/?url=rerun%2Bhttp%3A%2F%2F{LOOPBACK}%3A{self.port}%2Fproxy"

    def stop_command(self) -> str:
        return f"ucr3 viewer stop {self.pid}   (or: kill -- -{self.pid}, its whole process group)"


def state_dir() -> pathlib.Path:
    given = os.environ.get("UCR3_STATE_DIR")
    if given:
        return pathlib.Path(given)
    base = os.environ.get("XDG_STATE_HOME") or str(pathlib.Path.home() / ".local" / "state")
    return pathlib.Path(base) / "ucr3"


def _registry() -> pathlib.Path:
    return state_dir() / "viewers.json"


def _read() -> list[Viewer]:
    try:
        data = json.loads(_registry().read_text())
        return [Viewer(**v) for v in data if isinstance(v, dict)]
    except (OSError, ValueError, TypeError):
        return []


def _write(viewers: list[Viewer]) -> None:
    path = _registry()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps([asdict(v) for v in viewers], indent=1))


def listening(port: int, host: str = LOOPBACK) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def _group_alive(pid: int) -> bool:
    """Whether the process group that ``pid`` led still has a process."""
    popen = _STARTED.get(pid)
    if popen is not None:
        popen.poll()  # reap our own child: a zombie leader would keep its group
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _is_rerun(pgid: int) -> bool:
    """Whether a process of the group ``pgid`` is a rerun viewer (its command line names rerun;
    a group of a reused PID is not ours to end). The leader may be gone: its child, the native
    viewer, keeps the group. Without ``/proc`` (macOS) the group's liveness alone."""
    proc = pathlib.Path("/proc")
    if not proc.is_dir():
        return True
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and b"rerun" in (entry / "cmdline").read_bytes():
                return True
        except (OSError, IndexError, ValueError):
            continue
    return False


def running() -> list[Viewer]:
    """The viewers ucr3 started that still run (the registry pruned of the others)."""
    viewers = _read()
    alive = [v for v in viewers if _group_alive(v.pid) and listening(v.port)]
    if len(alive) != len(viewers):
        with contextlib.suppress(OSError):
            _write(alive)
    return alive


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def _page_answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2) as r:  # noqa: S310 - a loopback URL we built
            return r.status == 200
    except (urllib.error.URLError, OSError, ValueError):
        return False


def start(display: bool, port: int | None = None) -> Viewer:
    """A viewer ucr3 can send recordings to: one it started that still runs (the web one when
    there is no display), else a new one, native with a display and web without, on the default
    ports when free, else on free ones; returned once it listens (and its page answers)."""
    for v in running():
        if (v.web_port is None) == display:
            return v
    exe = rerun_executable()
    if not exe:
        raise RuntimeError("the 'rerun' command of rerun-sdk was not found (pip install rerun-sdk)")
    port = port or DEFAULT_PORT
    web = port + WEB_OFFSET if not display else None
    if listening(port) or (web is not None and listening(web)):  # another program's (a viewer ucr3 did not start): leave it
        port, web = _free_port(), (_free_port() if not display else None)
    args = [exe, "--bind", LOOPBACK, "--port", str(port)]
    if web is not None:
        args += ["--web-viewer", "--web-viewer-port", str(web)]
    env = {**os.environ, "CI": os.environ.get("CI", "1")}  # CI: no browser opened, no analytics prompt
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    _STARTED[proc.pid] = proc
    viewer = Viewer(proc.pid, port, web, time.time())
    deadline = time.monotonic() + START_TIMEOUT_S
    while not (listening(port) and (web is None or _page_answers(viewer.web_url or ""))):
        if proc.poll() is not None:
            raise RuntimeError(f"the rerun viewer exited with {proc.returncode} before it listened on {LOOPBACK}:{port}")
        if time.monotonic() > deadline:
            stop(proc.pid)
            raise RuntimeError(f"the rerun viewer did not listen on {LOOPBACK}:{port} within {START_TIMEOUT_S:.0f} s")
        time.sleep(0.05)
    _write([*running(), viewer])
    return viewer


def stop(pid: int | None = None) -> list[Viewer]:
    """End the whole process group of the viewer ``pid`` started by ucr3 (every one when None):
    SIGTERM, then SIGKILL after :data:`STOP_TIMEOUT_S`; returns the ones stopped. ValueError for a
    ``pid`` that is no viewer ucr3 started."""
    viewers = _read()
    chosen = [v for v in viewers if pid is None or v.pid == pid]
    if pid is not None and not chosen:
        known = ", ".join(str(v.pid) for v in running()) or "none"
        raise ValueError(f"The PID argument must be one of the viewers ucr3 started ({known}); got {pid}")
    for v in chosen:
        if _group_alive(v.pid) and _is_rerun(v.pid):
            _end_group(v.pid)
    _write([v for v in viewers if v not in chosen])
    return chosen


def _end_group(pid: int) -> None:
    for sig, wait in ((signal.SIGTERM, STOP_TIMEOUT_S), (signal.SIGKILL, STOP_TIMEOUT_S)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pid, sig)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            popen = _STARTED.get(pid)
            if popen is not None:
                popen.poll()  # reap our own child: a zombie leader keeps its group
            try:
                os.killpg(pid, 0)
            except ProcessLookupError:
                _STARTED.pop(pid, None)
                return
            time.sleep(0.05)


def send(rrd: pathlib.Path, recording_id: str, viewer: Viewer) -> None:
    """Stream the recording ``rrd`` (its data and its blueprint, under its own recording id) to
    ``viewer``; rerun's data loader reads the file."""
    import rerun as rr

    rec = rr.RecordingStream("ucr3", recording_id=recording_id, send_properties=False)
    rec.connect_grpc(viewer.url)
    try:
        rec.log_file_from_path(str(rrd))
        rec.flush()
    finally:
        rec.disconnect()
