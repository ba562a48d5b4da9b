"""Live viewing: ``ucr3 run CONFIG --live [ADDR]`` streams every run's recording
to a rerun viewer while the campaign computes, beside the files (which are
the same with and without ``--live``).

Without ``ADDR`` a viewer is spawned on this machine, its gRPC server bound
to 127.0.0.1 (the native viewer where there is a display, else the web
viewer, whose address is printed); ``ADDR`` connects to a running viewer or
``rerun --serve-grpc`` proxy: a port, ``host:port`` or a
``rerun+http://host:port/proxy`` URL.
"""

import os
import re
import socket

from ..io.files import quoted
from .viewers import DEFAULT_PORT, LOOPBACK  # one definition of the viewer's ports


def grpc_url(addr: str) -> str:
    """The ``rerun+http://host:port/proxy`` URL of ``addr`` (a port, ``host:port`` or such a URL).

    Raises ``ValueError`` naming ``--live`` for anything else.
    """
    addr = str(addr).strip()
    expected = "a port (1 to 65535), host:port or a rerun+http://host:port/proxy URL"
    m = re.fullmatch(r"(\d{1,5})", addr) or re.fullmatch(r"(?:[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:]+\]):(\d{1,5})", addr)
    m = m or re.fullmatch(r"rerun(?:\+https?)?://(?:[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:]+\])(?::(\d{1,5}))?/proxy", addr)
    if not m or (m.group(1) is not None and not 1 <= int(m.group(1)) <= 65535):
        raise ValueError(f"The '--live' option must be {expected}; got {quoted(addr)}")
    if re.fullmatch(r"\d{1,5}", addr):
        return f"rerun+http://{LOOPBACK}:{int(addr)}/proxy"
    return addr if addr.startswith("rerun") else f"rerun+http://{addr}/proxy"


def check_viewer(url: str, timeout_s: float = 3.0) -> str:
    """``url`` (a :func:`grpc_url`) when something accepts a connection at its host and port
    (a rerun viewer, one hopes: rerun checks the rest); ValueError naming ``--live`` otherwise,
    before anything runs (a campaign streamed to nothing would fail only after computing)."""
    m = re.fullmatch(r"rerun(?:\+https?)?://([A-Za-z0-9_.-]+|\[[0-9A-Fa-f:]+\])(?::(\d{1,5}))?/proxy", url)
    if m is None:
        raise ValueError(f"The '--live' option must be a rerun+http://host:port/proxy URL; got {quoted(url)}")
    host, port = m.group(1).strip("[]"), int(m.group(2) or DEFAULT_PORT)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return url
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(
            f"The '--live' option names {host}:{port}, where no viewer answers ({reason}): start one there "
            "(rerun --port PORT), or give --live without ADDR for ucr3 to start one; nothing was run"
        ) from None


def spawn_viewer(port: int = DEFAULT_PORT, display: bool | None = None) -> tuple[str, str]:
    """A local viewer bound to loopback (:func:`.viewers.start`: one ucr3 started that still
    runs, else a new one in a process group of its own): ``(gRPC URL, what to tell the user)``,
    the message naming its PID and the command that stops it."""
    from . import viewers

    if display is None:
        display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    known = {v.pid for v in viewers.running()}
    v = viewers.start(display, port)
    which = "the viewer ucr3 started before" if v.pid in known else "a new rerun viewer"
    where = f"open {v.web_url} in a browser" if v.web_url else f"{v.url}"
    return v.url, f"live: streaming to {which} ({where}; pid {v.pid}); it keeps running after the campaign: stop it with {v.stop_command()}"
