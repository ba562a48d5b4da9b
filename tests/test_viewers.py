"""Viewers that stop (issue 42, part 4): a viewer ucr3 starts runs in a process group of its own,
its PID and the command that stops it are printed, and the command ends the whole group;
``replay`` reuses a running ucr3 viewer, or picks free ports beside another program's, and the
URL it prints serves (an HTTP request, not a fixed wait)."""

import contextlib
import os
import re
import signal
import socket
import time
import urllib.request

import pytest

from pipeline.cli import main
from tests.factory import TINY, write


@pytest.fixture
def one_run(tmp_path, monkeypatch, capsys):
    """A finished one-run campaign, no display, and a state folder of this test's own."""
    monkeypatch.setenv("UCR3_STATE_DIR", str(tmp_path / "state"))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write(tmp_path, TINY.format(name="small", extra="").replace("[1.2, 1.36]", "[1.2]").replace("[0.5, 1.0]", "[1.0]"))
    logs = str(tmp_path / "logs")
    assert main(["run", str(path), "--logs", logs, "--quiet"]) == 0
    capsys.readouterr()
    assert main(["table", "small", "--logs", logs, "--format", "csv", "--columns", "run_id"]) == 0
    run_id = capsys.readouterr().out.split()[1]
    started = []
    yield logs, run_id, started
    for pid in started:  # whatever a failed assertion left running: its whole group
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pid, signal.SIGKILL)


def _replay(logs, run_id, capsys, started):
    assert main(["replay", run_id, "--logs", logs]) == 0
    out = capsys.readouterr().out
    pid = int(re.search(r"\(pid (\d+)\)", out).group(1))
    started.append(pid)
    url = re.search(r"open (http://127\.0\.0\.1:\d+/\S+) in a browser", out).group(1)
    return out, pid, url


def _serves(url):
    with urllib.request.urlopen(url, timeout=10) as r:
        return r.status == 200 and b"<" in r.read(200)


def _group_gone(pid, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_replay_serves_the_url_it_prints_and_the_printed_command_stops_the_group(one_run, capsys):
    logs, run_id, started = one_run
    out, pid, url = _replay(logs, run_id, capsys, started)
    assert _serves(url)
    assert f"ucr3 viewer stop {pid}" in out and f"kill -- -{pid}" in out
    members = [p for p in os.listdir("/proc") if p.isdigit() and _pgid(p) == pid]
    assert len(members) >= 2  # the rerun wrapper and the native viewer it started: one group
    cmdline = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
    assert cmdline[cmdline.index(b"--bind") + 1] == b"127.0.0.1"  # loopback only
    again, pid_again, url_again = _replay(logs, run_id, capsys, started)
    assert pid_again == pid and url_again == url and "the viewer ucr3 started before" in again
    assert main(["viewer", "list"]) == 0 and f"pid {pid}:" in capsys.readouterr().out
    assert main(["viewer", "stop", str(pid)]) == 0
    assert capsys.readouterr().out.startswith(f"stopped 1 viewer(s): pid {pid}")
    assert _group_gone(pid)
    assert main(["viewer", "list"]) == 0 and "no viewer that ucr3 started is running" in capsys.readouterr().out
    assert main(["viewer", "stop", "12345678"]) == 2


def _pgid(pid: str) -> int:
    try:
        return int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[2])
    except (OSError, IndexError, ValueError):
        return -1


def test_beside_a_port_another_program_holds_replay_picks_free_ports(one_run, capsys):
    logs, run_id, started = one_run
    with socket.socket() as other:  # another program on the viewer's ports (a viewer ucr3 did not start, say)
        other.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            other.bind(("127.0.0.1", 9876))
        except OSError:
            pass  # already held (another test's viewer): the same situation
        else:
            other.listen()
        out, pid, url = _replay(logs, run_id, capsys, started)
        assert ":9876/" not in url and ":10090/" not in url
        assert _serves(url)
    assert main(["viewer", "stop"]) == 0 and _group_gone(pid)
