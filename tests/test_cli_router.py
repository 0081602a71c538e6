"""``swarm-bridge router``: two buses in client mode meet through it; it stops on signals."""

from __future__ import annotations

import signal
import subprocess

import pytest
from share_util import (
    Publishing,
    connect_config,
    free_port,
    listen_config,
    subprocess_env,
    swarm_bridge_cmd,
    wait_until,
)

from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM])
def test_router_carries_a_swarm_and_stops(stop):
    port = free_port()
    proc = subprocess.Popen(swarm_bridge_cmd("router", "--listen", f"tcp/127.0.0.1:{port}"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=subprocess_env())
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline()
        assert ready.startswith("swarm-bridge router: ready"), ready + proc.stderr.read()
        assert f"tcp/127.0.0.1:{port}" in ready
        with open_session(connect_config(port, mode="client")) as sa, \
                open_session(connect_config(port, mode="client")) as sb, \
                SwarmBus(sa, "r") as bus_a, SwarmBus(sb, "r") as bus_b, \
                Publishing(bus_a.member(1)), Publishing(bus_b.member(2)):
            wait_until(lambda: set(bus_a.latest()) == {1, 2} == set(bus_b.latest()), 10.0)
        proc.send_signal(stop)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert "stopped" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_router_port_in_use_fails_clearly():
    port = free_port()
    with open_session(listen_config(port)):
        proc = subprocess.run(swarm_bridge_cmd("router", "--listen", f"tcp/127.0.0.1:{port}"),
                              capture_output=True, text=True, timeout=60, env=subprocess_env(),
                              check=False)
    assert proc.returncode == 1
    assert "cannot open a Zenoh router session" in proc.stderr
