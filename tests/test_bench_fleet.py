"""``bench fleet``'s vehicle-sim process: its output is drained, so a chatty one never blocks."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from swarm_bridge.bench import fleet

pytestmark = pytest.mark.protocol

CHATTY = """
import sys, time
print("vehicle-sim ready", flush=True)
for _ in range(4096):  # 1 MiB on stderr: far more than a pipe buffer (64 KiB)
    sys.stderr.write("x" * 255 + "\\n")
sys.stderr.flush()
open(sys.argv[1], "w").write("done")
time.sleep(600)
"""


def test_a_chatty_vehicle_sim_never_blocks_on_its_stderr(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    done = tmp_path / "done"
    monkeypatch.setattr(fleet, "vehicle_sim_argv",
                        lambda count, base, flavour, stats: [sys.executable, "-c", CHATTY,
                                                             str(done)])
    sim = fleet.SimProcess(1, "px4", tmp_path / "stats.json")
    try:
        deadline = time.monotonic() + 60.0
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert done.exists(), "the child blocked writing its stderr"
        assert sim.cpu_seconds() >= 0.0
    finally:
        summary = sim.close()
    assert summary == {}  # the stand-in writes no --stats file
    assert not sim.child.running()
    assert (tmp_path / "stats.log").read_text().count("x" * 255) == 4096


def test_a_vehicle_sim_that_dies_before_ready_is_reported_with_its_output(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fleet, "vehicle_sim_argv",
                        lambda count, base, flavour, stats: [
                            sys.executable, "-c",
                            "import sys; sys.exit('vehicle-sim: cannot bind 127.0.0.1:1')"])
    with pytest.raises(RuntimeError, match="cannot bind"):
        fleet.SimProcess(1, "px4", tmp_path / "stats.json")
