"""``vehicle_sim.fault_proxy``: seeded loss, duplication and reordering of UDP datagrams in
both directions, one upstream socket per client, bad settings refused; the
``python -m vehicle_sim.fault_proxy`` tool."""

from __future__ import annotations

import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest

from vehicle_sim.fault_proxy import FaultProxy, Faults, main

pytestmark = pytest.mark.protocol


@pytest.fixture
def echo() -> Iterator[socket.socket]:
    """A UDP socket on loopback that the tests answer from (the 'vehicle')."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def client() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.3)
    return sock


def receive_all(sock: socket.socket, quiet: float = 0.3) -> list[bytes]:
    """Every datagram until ``quiet`` s pass without one."""
    sock.settimeout(quiet)
    got = []
    while True:
        try:
            got.append(sock.recvfrom(2048)[0])
        except TimeoutError:
            return got


def send_through(faults: Faults, seed: int, echo: socket.socket, n: int = 200) -> list[bytes]:
    """``n`` numbered datagrams from a client through a proxy; what reached ``echo``."""
    with FaultProxy(echo.getsockname(), faults, seed) as proxy, client() as sender:
        for k in range(n):
            sender.sendto(b"%d" % k, ("127.0.0.1", proxy.port))
            time.sleep(0.0005)
        got = receive_all(echo)
        assert proxy.stats.to_target.received == n
        assert proxy.stats.to_target.sent == len(got)
    return got


def test_loss_drops_about_that_share_and_the_seed_repeats_it(echo: socket.socket) -> None:
    first = send_through(Faults(loss=0.3), 7, echo)
    again = send_through(Faults(loss=0.3), 7, echo)
    other = send_through(Faults(loss=0.3), 8, echo)
    assert 0.2 * 200 < 200 - len(first) < 0.4 * 200
    assert first == again
    assert first != other
    assert first == sorted(first, key=int)  # no reordering asked for


def test_every_datagram_duplicated(echo: socket.socket) -> None:
    got = send_through(Faults(duplicate=1.0, hold=0.01), 1, echo, n=50)
    assert sorted(got, key=int) == sorted([b"%d" % k for k in range(50)] * 2, key=int)


def test_held_back_datagrams_arrive_after_later_ones(echo: socket.socket) -> None:
    got = send_through(Faults(reorder=0.3, hold=0.05), 3, echo)
    assert sorted(got, key=int) == [b"%d" % k for k in range(200)]  # nothing lost
    assert got != sorted(got, key=int)


def test_answers_go_back_to_each_client_through_its_own_socket(echo: socket.socket) -> None:
    with FaultProxy(echo.getsockname(), Faults()) as proxy, client() as a, client() as b:
        peers = set()
        for sender, text in ((a, b"from a"), (b, b"from b")):
            sender.sendto(text, ("127.0.0.1", proxy.port))
            data, peer = echo.recvfrom(2048)
            assert data == text
            peers.add(peer)
            echo.sendto(b"answer " + data, peer)
            assert sender.recvfrom(2048) == (b"answer " + text, ("127.0.0.1", proxy.port))
        assert len(peers) == 2  # the vehicle sees two peers, as without the proxy
        assert proxy.stats.to_client.sent == 2
        assert proxy.connection == f"udpout:127.0.0.1:{proxy.port}"


def test_a_held_direction_is_released_in_order_while_the_other_flows(
        echo: socket.socket) -> None:
    with FaultProxy(echo.getsockname(), Faults()) as proxy, client() as sender:
        sender.sendto(b"hello", ("127.0.0.1", proxy.port))
        _, peer = echo.recvfrom(2048)
        proxy.hold("to_client", 0.5)
        for k in range(5):
            echo.sendto(b"%d" % k, peer)
        sender.sendto(b"setpoint", ("127.0.0.1", proxy.port))
        assert echo.recvfrom(2048)[0] == b"setpoint"  # the other direction still flows
        with pytest.raises(TimeoutError):
            sender.recvfrom(2048)  # 0.3 s: still held
        assert receive_all(sender, quiet=1.0) == [b"%d" % k for k in range(5)]
        with pytest.raises(ValueError, match="direction"):
            proxy.hold("sideways", 1.0)
        with pytest.raises(ValueError, match="finite"):
            proxy.hold("to_client", math.nan)


@pytest.mark.parametrize("bad", [{"loss": 1.5}, {"duplicate": -0.1}, {"reorder": float("nan")},
                                 {"hold": -1.0}, {"hold": float("inf")}])
def test_bad_faults_are_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        Faults(**bad)


def test_the_tool_refuses_a_bad_endpoint_and_probability(
        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--to", "nowhere"])
    with pytest.raises(SystemExit):
        main(["--to", "127.0.0.1:14560", "--loss", "2"])
    assert "probability" in capsys.readouterr().err


def test_the_tool_forwards_and_prints_its_counters_on_sigint(echo: socket.socket) -> None:
    host, port = echo.getsockname()
    child = subprocess.Popen(
        [sys.executable, "-m", "vehicle_sim.fault_proxy", "--to", f"{host}:{port}",
         "--duplicate", "1", "--hold", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        ready = child.stdout.readline()
        assert ready.startswith("fault-proxy ready: udpout:127.0.0.1:")
        proxy_port = int(ready.split()[2].rsplit(":", 1)[1])
        with client() as sender:
            sender.sendto(b"hello", ("127.0.0.1", proxy_port))
            assert receive_all(echo, quiet=1.0) == [b"hello", b"hello"]
        child.send_signal(signal.SIGINT)
        out, _ = child.communicate(timeout=20)
        assert child.returncode == 0
        assert "to_target=DirectionStats(received=1, dropped=0, reordered=0, duplicated=1" in out
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate(timeout=10)
