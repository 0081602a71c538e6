"""Children of a SITL run die with their parent, even one killed outright."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.protocol

PARENT = """
import sys, time
from swarm_bridge.sitl.processes import Child
child = Child("sleeper", [sys.executable, "-c", "import time; time.sleep(120)"])
print(child.pid, flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    """Running (not gone, not a zombie waiting for its new parent to reap it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_children_die_when_the_parent_is_killed(sig: signal.Signals) -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    child_pid = None
    try:
        assert parent.stdout is not None
        child_pid = int(parent.stdout.readline())
        assert _alive(child_pid)
        parent.send_signal(sig)
        parent.wait(30.0)
        deadline = time.monotonic() + 30.0
        while _alive(child_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(child_pid)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(10.0)
        if child_pid is not None and _alive(child_pid):
            os.kill(child_pid, signal.SIGKILL)


STUCK = """
import faulthandler, signal, sys, time
signal.signal(signal.SIGTERM, lambda *_: None)  # asked to stop, and does not
faulthandler.register(signal.SIGUSR1, file=sys.stdout, all_threads=True)
print("stuck", flush=True)
def waiting_forever():
    while True:
        time.sleep(0.05)
waiting_forever()
"""


def test_a_child_killed_after_its_grace_first_writes_its_tracebacks(tmp_path: Path) -> None:
    from swarm_bridge.sitl.processes import Child

    log = tmp_path / "stuck.log"
    child = Child("stuck", [sys.executable, "-c", STUCK], log)
    child.wait_for_line("stuck", timeout=60.0)
    code = child.stop(grace=0.5, dump=signal.SIGUSR1)
    assert code == -signal.SIGKILL
    assert "in waiting_forever" in log.read_text()
