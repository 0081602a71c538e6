"""``swarm-bridge sitl --secure``: keys in the run's folder, every vehicle signing its
MAVLink, the agents on mutual-TLS Zenoh as their workers' host identities; the swarm
still flocks."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytestmark = pytest.mark.protocol
ROOT = Path(__file__).resolve().parent.parent
INITIAL = "sysid,x,y,vx,vy\n1,-10.0,0.0,0,0\n2,0.0,8.0,0,0\n3,10.0,0.0,0,0\n"


def _frames(tlog: Path) -> list[bytes]:
    """The raw MAVLink 2 frames of a tlog (8-byte timestamp before each frame)."""
    data, frames, i = tlog.read_bytes(), [], 0
    while i + 8 + 12 <= len(data):
        start = i + 8
        if data[start] != mavlink.PROTOCOL_MARKER_V2:
            break
        length = 12 + data[start + 1] + (13 if data[start + 2] & 1 else 0)
        frames.append(data[start:start + length])
        i = start + length
    return frames


def test_secure_run_flies_signed_over_mtls(tmp_path):
    initial = tmp_path / "initial.csv"
    initial.write_text(INITIAL)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm_bridge", "sitl", "--config",
         str(ROOT / "configs" / "aggregation.toml"), "--initial", str(initial), "--duration",
         "10", "--flavour", "mixed", "--workers", "2", "--out", str(out), "--no-live",
         "--secure"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, stderr[-4000:]
    keys = out / "keys"
    router = json.loads((keys / "router.json5").read_text().split("\n", 1)[1])
    assert router["listen"]["endpoints"][0].startswith("tls/127.0.0.1:")
    assert router["access_control"]["default_permission"] == "deny"
    assert sorted(p.name for p in keys.glob("host-*.json5")) == ["host-0.json5", "host-1.json5"]
    for sysid in (1, 2, 3):
        assert (keys / f"mavlink-{sysid}.key").is_file()
        assert (keys / f"mavlink-{sysid}.key.timestamp").is_file()   # the agent signed
    spec = json.loads((out / "workers" / "worker-0.spec.json").read_text())
    assert spec["zenoh_config"].endswith("host-0.json5")
    tlogs = sorted((out / "tlogs").glob("*.tlog"))
    assert len(tlogs) == 3
    for tlog in tlogs:   # what each vehicle sent and took in: all signed, all MAVLink 2
        frames = _frames(tlog)
        assert sum(8 + len(f) for f in frames) == tlog.stat().st_size, tlog
        assert frames and all(f[2] & mavlink.MAVLINK_IFLAG_SIGNED for f in frames), tlog
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n"] == 3 and metrics["components"] == 1
