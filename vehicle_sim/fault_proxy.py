"""A lossy UDP link between MAVLink clients and one vehicle: seeded loss, duplication and
reordering, in both directions.

A :class:`FaultProxy` listens on a UDP port of its own; point a client at it instead of
the vehicle (``udpout:127.0.0.1:<proxy port>``) and it forwards every datagram to the
target (``host, port``) and every answer back, each through :class:`Faults`:

- ``loss``: the probability that a datagram is dropped;
- ``reorder``: the probability that a datagram that passes is held back for a time drawn
  uniformly from ``[0, hold]`` s, so that later ones overtake it;
- ``duplicate``: the probability that a datagram that passes is sent once more, after a
  further ``[0, hold]`` s.

:meth:`FaultProxy.hold` holds one direction back for a while and then releases what it
held, in order, at once: a stalled sender (a process stopped or starved of CPU) whose
datagrams wait in a socket buffer, as the vehicle's telemetry does when vehicle-sim
stalls while the client's setpoints still reach it.

Each client address gets its own socket toward the target, so the vehicle sees one peer
per client, as without the proxy. The two directions draw from their own
``random.Random`` (seeds ``seed`` and ``seed + 1``): the same seed and traffic give the
same faults. One thread runs a ``selectors`` loop; :meth:`FaultProxy.stop` (or leaving the
``with`` block) closes every socket. A MAVLink datagram holds whole frames, so a dropped
or repeated datagram drops or repeats whole messages, as a radio that loses packets does.

As a tool::

    python -m vehicle_sim.fault_proxy --to 127.0.0.1:14560 --listen 127.0.0.1:14570 \\
        --loss 0.3 --duplicate 0.1 --reorder 0.1 --seed 1
"""

from __future__ import annotations

import argparse
import contextlib
import heapq
import itertools
import math
import random
import selectors
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field

MAX_DATAGRAM = 65535
"""Bytes read per datagram (the UDP maximum)."""


@dataclass(frozen=True)
class Faults:
    """What happens to each datagram: probabilities in [0, 1] and ``hold`` in s (>= 0)."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    hold: float = 0.05

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        if not (isinstance(self.hold, (int, float)) and math.isfinite(self.hold)
                and self.hold >= 0.0):
            raise ValueError(f"hold must be a finite time >= 0 s, got {self.hold!r}")


@dataclass
class DirectionStats:
    """Counters of one direction: datagrams received, dropped, held back (reordered),
    duplicated, and sent (duplicates included)."""

    received: int = 0
    dropped: int = 0
    reordered: int = 0
    duplicated: int = 0
    sent: int = 0


@dataclass
class ProxyStats:
    """``to_target``: clients to the vehicle; ``to_client``: the vehicle's answers."""

    to_target: DirectionStats = field(default_factory=DirectionStats)
    to_client: DirectionStats = field(default_factory=DirectionStats)


class FaultProxy:
    """Forwards UDP between clients and ``target`` through :class:`Faults`; see the module
    docstring.

    Parameters
    ----------
    target:
        (host, port) of the vehicle.
    faults:
        The faults of both directions.
    seed:
        Seed of the faults (the reverse direction uses ``seed + 1``).
    listen:
        (host, port) the clients send to; port 0 picks a free one (:attr:`port`).
    """

    def __init__(self, target: tuple[str, int], faults: Faults, seed: int = 0,
                 listen: tuple[str, int] = ("127.0.0.1", 0)) -> None:
        self.target = target
        self.faults = faults
        self.stats = ProxyStats()
        self._rng = {"to_target": random.Random(seed), "to_client": random.Random(seed + 1)}
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(listen)
        self._front.setblocking(False)
        self._upstream: dict[tuple[str, int], socket.socket] = {}
        self._client_of: dict[socket.socket, tuple[str, int]] = {}
        self._queue: list[tuple[float, int, socket.socket, tuple[str, int], bytes]] = []
        self._order = itertools.count()
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._front, selectors.EVENT_READ)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._selector.register(self._wake_r, selectors.EVENT_READ)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._held_until = {"to_target": -math.inf, "to_client": -math.inf}

    @property
    def port(self) -> int:
        """The UDP port clients send to."""
        return int(self._front.getsockname()[1])

    @property
    def connection(self) -> str:
        """The pymavlink connection string of the proxy (``udpout:HOST:PORT``)."""
        host, port = self._front.getsockname()[:2]
        return f"udpout:{host}:{port}"

    def start(self) -> FaultProxy:
        """Run the forwarding loop in a background thread."""
        if self._thread is not None:
            raise RuntimeError("fault proxy already started")
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and close every socket (idempotent)."""
        self._stop.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self._close()

    def hold(self, direction: str, seconds: float) -> None:
        """Hold every datagram of ``direction`` (``to_target``: the clients' to the vehicle;
        ``to_client``: the vehicle's answers) that passes the faults in the next
        ``seconds`` s, then release them in order, at once."""
        if direction not in self._held_until:
            raise ValueError(f"direction must be to_target or to_client, got {direction!r}")
        if not (math.isfinite(seconds) and seconds >= 0.0):
            raise ValueError(f"hold must be a finite time >= 0 s, got {seconds!r}")
        self._held_until[direction] = time.monotonic() + seconds

    def __enter__(self) -> FaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------- the loop
    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            wait = max(0.0, self._queue[0][0] - now) if self._queue else 0.5
            for key, _ in self._selector.select(min(wait, 0.5)):
                sock = key.fileobj
                if sock is self._wake_r:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                    continue
                assert isinstance(sock, socket.socket)
                self._drain(sock)
            self._release(time.monotonic())

    def _drain(self, sock: socket.socket) -> None:
        """Read every datagram waiting on ``sock`` and pass it through the faults."""
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from a target not listening yet
                return
            if sock is self._front:
                self._pass("to_target", self._upstream_for(addr), self.target, data)
            else:
                client = self._client_of.get(sock)
                if client is not None:
                    self._pass("to_client", self._front, client, data)

    def _upstream_for(self, client: tuple[str, int]) -> socket.socket:
        sock = self._upstream.get(client)
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((self._front.getsockname()[0], 0))
            sock.setblocking(False)
            self._upstream[client] = sock
            self._client_of[sock] = client
            self._selector.register(sock, selectors.EVENT_READ)
        return sock

    def _pass(self, direction: str, sock: socket.socket, to: tuple[str, int],
              data: bytes) -> None:
        rng = self._rng[direction]
        stats: DirectionStats = getattr(self.stats, direction)
        faults = self.faults
        stats.received += 1
        if rng.random() < faults.loss:
            stats.dropped += 1
            return
        at = max(time.monotonic(), self._held_until[direction])
        if rng.random() < faults.reorder:
            stats.reordered += 1
            at += rng.uniform(0.0, faults.hold)
        self._schedule(at, sock, to, data)
        if rng.random() < faults.duplicate:
            stats.duplicated += 1
            self._schedule(at + rng.uniform(0.0, faults.hold), sock, to, data)

    def _schedule(self, at: float, sock: socket.socket, to: tuple[str, int],
                  data: bytes) -> None:
        heapq.heappush(self._queue, (at, next(self._order), sock, to, data))

    def _release(self, now: float) -> None:
        """Send every datagram whose time has come, in time order."""
        queue = self._queue
        while queue and queue[0][0] <= now:
            _, _, sock, to, data = heapq.heappop(queue)
            direction = self.stats.to_client if sock is self._front else self.stats.to_target
            direction.sent += 1  # counted first: the receiver may look as soon as it is sent
            try:
                sock.sendto(data, to)
            except OSError:  # a full buffer or an unreachable peer: a loss like any other
                direction.sent -= 1
                direction.dropped += 1

    def _close(self) -> None:
        with contextlib.suppress(KeyError, ValueError, OSError):
            self._selector.close()
        for sock in [self._front, self._wake_r, self._wake_w, *self._upstream.values()]:
            with contextlib.suppress(OSError):
                sock.close()


def _endpoint(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    """``python -m vehicle_sim.fault_proxy``: run a proxy until SIGINT/SIGTERM, then print
    its counters."""
    parser = argparse.ArgumentParser(prog="python -m vehicle_sim.fault_proxy",
                                     description="A lossy UDP link in front of one vehicle.")
    parser.add_argument("--to", type=_endpoint, required=True, metavar="HOST:PORT",
                        help="the vehicle's UDP endpoint")
    parser.add_argument("--listen", type=_endpoint, default=("127.0.0.1", 0),
                        metavar="HOST:PORT", help="where clients send (default: a free port)")
    parser.add_argument("--loss", type=_probability, default=0.0)
    parser.add_argument("--duplicate", type=_probability, default=0.0)
    parser.add_argument("--reorder", type=_probability, default=0.0)
    parser.add_argument("--hold", type=float, default=0.05,
                        help="s a held-back or duplicated datagram is delayed at most")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        faults = Faults(args.loss, args.duplicate, args.reorder, args.hold)
        proxy = FaultProxy(args.to, faults, args.seed, args.listen)
    except (ValueError, OSError) as exc:
        print(f"fault-proxy: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    with proxy:
        print(f"fault-proxy ready: {proxy.connection} -> {args.to[0]}:{args.to[1]}", flush=True)
        stop.wait()
    print(f"fault-proxy stats: {proxy.stats}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
