"""Many vehicles on one asyncio event loop: UDP endpoints, fixed-step physics, tlogs.

:class:`Fleet` owns the loop. ``await fleet.run()`` runs it in the caller's loop (the
CLI); ``fleet.start()`` / ``fleet.stop()`` (or ``with Fleet(cfg) as fleet:``) run it in a
background thread (tests, in-process use). Vehicle k listens on ``bind:(base_port + k)``
with system id ``sysid_base + k``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pymap3d

import mavsign
from sitl_origin import DEFAULT_ORIGIN
from vehicle_sim.batch import SteadyFlight
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS
from vehicle_sim.physics import GpsNoise, Wind
from vehicle_sim.vehicle import FLAVOURS, PX4, Home, Vehicle

T = TypeVar("T")

DEFAULT_HOME = Home(*DEFAULT_ORIGIN)  # ArduPilot SITL's CMAC, also swarm.origin's default


@dataclass
class FleetConfig:
    """Everything a fleet needs.

    ``home`` is the swarm-frame origin; ``positions`` maps sysid -> ENU offset (m) of that
    vehicle's home from ``home``; vehicles not listed are laid out on a grid of
    ``spacing`` metres (east, then north). ``physics_rate`` in Hz. ``wind`` =
    (speed m/s, from-direction deg, gust m/s). ``gps_noise`` in metres (1-sigma).
    ``params`` are parameter values set on every vehicle at boot (as PARAM_SET would).
    ``signing_key`` is a MAVLink 2 key file (64 hex characters) every vehicle boots with,
    signing on; ``{sysid}`` in it is replaced by each vehicle's sysid (one key each).
    ``streams`` maps a message name to its boot-time stream rate in Hz (0 off), replacing
    the flavour's default (:meth:`Vehicle.set_stream_rate`).
    """

    count: int = 1
    base_port: int = 14560
    sysid_base: int = 1
    flavour: str = "ardupilot"
    bind: str = "127.0.0.1"
    home: Home = field(default_factory=lambda: Home(DEFAULT_HOME.lat, DEFAULT_HOME.lon,
                                                    DEFAULT_HOME.alt))
    outs: list[tuple[str, int]] = field(default_factory=list)
    positions: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    spacing: float = 5.0
    tlog_dir: Path | None = None
    seed: int = 0
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gps_noise: float = 0.0
    physics_rate: float = 100.0
    max_peers: int = 8
    peer_timeout: float = 10.0
    params: dict[str, float] = field(default_factory=dict)
    signing_key: str | None = None
    streams: dict[str, float] = field(default_factory=dict)

    def signing_key_of(self, sysid: int) -> bytes | None:
        """Vehicle ``sysid``'s signing key (``None`` without ``signing_key``).

        Raises
        ------
        ValueError
            (:class:`mavsign.KeyFileError`) naming the file, if it is missing or malformed.
        """
        if self.signing_key is None:
            return None
        return mavsign.read_key(self.signing_key.replace("{sysid}", str(sysid)))

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad field."""
        if not 1 <= self.count <= 255:
            raise ValueError(f"count must be 1..255, got {self.count}")
        if self.sysid_base < 1 or self.sysid_base + self.count - 1 > 255:
            raise ValueError(f"sysids {self.sysid_base}..{self.sysid_base + self.count - 1} "
                             "must lie in 1..255")
        if self.base_port < 1 or self.base_port + self.count - 1 > 65535:
            raise ValueError(f"ports {self.base_port}..{self.base_port + self.count - 1} "
                             "must lie in 1..65535")
        if self.flavour not in FLAVOURS:
            raise ValueError(f"flavour must be one of {', '.join(FLAVOURS)}, got {self.flavour!r}")
        if not (10.0 <= self.physics_rate <= 1000.0):
            raise ValueError(f"physics rate must be 10..1000 Hz, got {self.physics_rate}")
        h = self.home
        if not (math.isfinite(h.lat) and math.isfinite(h.lon) and math.isfinite(h.alt)
                and abs(h.lat) <= 90 and abs(h.lon) <= 180):
            raise ValueError(f"home must be a valid LAT,LON,ALT, got {h}")
        last = self.sysid_base + self.count - 1
        for sysid in self.positions:
            if not self.sysid_base <= sysid <= last:
                raise ValueError(f"positions: sysid {sysid} is not in the fleet "
                                 f"({self.sysid_base}..{last})")
        if self.gps_noise < 0 or any(not math.isfinite(w) for w in self.wind):
            raise ValueError("wind and gps noise must be finite and non-negative")
        table = PX4_PARAMS if self.flavour == PX4 else ARDUPILOT_PARAMS
        known = {spec.name for spec in table}
        for name, value in self.params.items():
            if name not in known:
                raise ValueError(f"param {name}: not a parameter of the {self.flavour} flavour")
            if not math.isfinite(value):
                raise ValueError(f"param {name}: non-finite value {value!r}")
        for sysid in range(self.sysid_base, last + 1):
            self.signing_key_of(sysid)

    def enu_offset(self, k: int) -> tuple[float, float, float]:
        """ENU offset (m) of vehicle k's home from the swarm origin."""
        sysid = self.sysid_base + k
        if sysid in self.positions:
            return self.positions[sysid]
        cols = max(1, math.ceil(math.sqrt(self.count)))
        return ((k % cols) * self.spacing, (k // cols) * self.spacing, 0.0)

    def vehicle_home(self, k: int) -> Home:
        """WGS-84 home of vehicle k (its LOCAL_POSITION_NED origin)."""
        e, n, u = self.enu_offset(k)
        h = self.home
        if e == 0.0 and n == 0.0 and u == 0.0:
            return Home(h.lat, h.lon, h.alt)
        lat, lon, alt = pymap3d.enu2geodetic(e, n, u, h.lat, h.lon, h.alt)
        return Home(float(lat), float(lon), float(alt))


_TLOG_STAMP = struct.Struct(">Q").pack
_wall = time.time


class TlogWriter:
    """A MAVProxy-style tlog: per packet an 8-byte big-endian µs timestamp, then the bytes."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._f = path.open("ab", buffering=64 * 1024)
        self._write = self._f.write

    def write(self, buf: bytes) -> None:
        """Append ``buf`` (one packet) stamped with the wall clock's µs."""
        self._write(_TLOG_STAMP(int(_wall() * 1e6)) + buf)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._f.flush()
            self._f.close()


MAX_DATAGRAM = 65535  # bytes: the largest UDP payload read
READ_ROUNDS = 64  # rounds of one datagram from each ready socket per wake (fairness)
RCVBUF = 1 << 18  # bytes of receive buffer per vehicle socket


class _VehicleSocket:
    """Vehicle ``v``'s bound non-blocking UDP socket, read by the fleet's poller.

    The vehicle sends with ``sock.sendto`` directly (no asyncio transport: a full send
    buffer is a dropped datagram, counted in ``tx_errors``); :meth:`read` hands one
    datagram to ``v.on_datagram``. An ICMP error from an earlier send
    (``ConnectionRefusedError`` on Linux) is counted as a tx error, as the transport's
    ``error_received`` did.
    """

    def __init__(self, v: Vehicle, bind: str, port: int) -> None:
        family, kind, proto, _, addr = socket.getaddrinfo(bind, port, type=socket.SOCK_DGRAM)[0]
        self.vehicle = v
        self.sock = socket.socket(family, kind, proto)
        try:
            self.sock.setblocking(False)
            with contextlib.suppress(OSError):
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
            self.sock.bind(addr)
        except OSError:
            self.sock.close()
            raise
        self._recvfrom = self.sock.recvfrom

    def read(self) -> None:
        """Read one datagram (the socket is ready) and hand it to the vehicle."""
        try:
            data, addr = self._recvfrom(MAX_DATAGRAM)
        except BlockingIOError:
            return
        except OSError:
            self.vehicle.stats.tx_errors += 1
            return
        self.vehicle.on_datagram(data, addr)


class _SocketPoller:
    """Every vehicle socket in one level-triggered epoll set, whose descriptor is the
    event loop's only reader: a wake reads one datagram from each ready socket per round
    (one ``recvfrom`` per datagram, none that finds the socket empty), for up to
    :data:`READ_ROUNDS` rounds, a round's ``epoll_wait`` for all sockets at once."""

    def __init__(self) -> None:
        self._epoll = select.epoll()
        self._by_fd: dict[int, _VehicleSocket] = {}

    def fileno(self) -> int:
        """The epoll descriptor (readable while a socket is)."""
        return self._epoll.fileno()

    def add(self, vs: _VehicleSocket) -> None:
        fd = vs.sock.fileno()
        self._by_fd[fd] = vs
        self._epoll.register(fd, select.EPOLLIN)

    def read(self) -> None:
        """Read what the ready sockets hold (the loop's reader callback)."""
        poll = self._epoll.poll
        by_fd = self._by_fd
        for _ in range(READ_ROUNDS):
            events = poll(0)
            if not events:
                return
            for fd, _ in events:
                by_fd[fd].read()

    def close(self) -> None:
        self._epoll.close()
        self._by_fd.clear()


def service_due(vehicles: Sequence[Vehicle], now: float) -> None:
    """:meth:`Vehicle.service` every vehicle of ``vehicles`` that has work due at ``now``
    (s, their clock's time): the others' calls would only read the clock."""
    for v in vehicles:
        if now >= v.quiet_until:
            v.service()


@dataclass
class FleetStats:
    """Scheduler counters: physics steps run, ticks, steps skipped when the loop fell behind."""

    steps: int = 0
    ticks: int = 0
    skipped_steps: int = 0


class Fleet:
    """N simulated vehicles sharing one event loop."""

    def __init__(self, config: FleetConfig) -> None:
        config.validate()
        self.config = config
        self.stats = FleetStats()
        self.vehicles: list[Vehicle] = []
        rng = random.Random(config.seed)
        dt = 1.0 / config.physics_rate
        speed, direction, gust = config.wind
        for k in range(config.count):
            vseed = rng.getrandbits(32)
            wind = Wind(speed=speed, direction=direction, gust=gust,
                        rng=random.Random(vseed))
            gps = GpsNoise(sigma=config.gps_noise, rng=random.Random(vseed + 1))
            self.vehicles.append(Vehicle(config.sysid_base + k, config.flavour,
                                         config.vehicle_home(k), dt=dt, wind=wind,
                                         gps_noise=gps, max_peers=config.max_peers,
                                         peer_timeout=config.peer_timeout,
                                         signing_key=config.signing_key_of(
                                             config.sysid_base + k)))
            for name, value in config.params.items():
                self.vehicles[-1].set_param(name, value)
            for name, rate in config.streams.items():
                self.vehicles[-1].set_stream_rate(name, rate)
        self.flight = SteadyFlight(self.vehicles, dt)
        """Steps every vehicle; the steady ones' flight state as arrays."""
        self._sockets: list[_VehicleSocket] = []
        self._poller: _SocketPoller | None = None
        self._tlogs: list[TlogWriter] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.run_seconds = 0.0

    # ---------------------------------------------------------------- accessors
    def vehicle(self, sysid: int) -> Vehicle:
        """The vehicle with system id ``sysid``."""
        return self.vehicles[sysid - self.config.sysid_base]

    def reboot(self, sysid: int) -> None:
        """Restart vehicle ``sysid``'s autopilot now, armed or not, in flight or not (a
        test hook: a brown-out or watchdog reset; :meth:`Vehicle.reboot`)."""
        vehicle = self.vehicle(sysid)
        self.call(vehicle.reboot)

    def summary(self) -> dict[str, Any]:
        """Scheduler counters and every vehicle's receive/send counters summed (plain dict,
        JSON-ready): what a benchmark needs to see that physics kept up and what got through;
        ``array_steps`` / ``own_steps`` are the vehicle-steps flown in the steady arrays and
        by each vehicle's own step (:class:`SteadyFlight`).
        """
        totals: dict[str, int] = {}
        for v in self.vehicles:
            for name, value in vars(v.stats).items():
                if isinstance(value, int):
                    totals[name] = totals.get(name, 0) + value
            totals["rx_dropped"] = totals.get("rx_dropped", 0) + v.stats.rx_dropped
        s = self.stats
        f = self.flight
        return {"vehicles": len(self.vehicles), "physics_rate_hz": self.config.physics_rate,
                "ticks": s.ticks, "steps": s.steps, "skipped_steps": s.skipped_steps,
                "array_steps": f.array_steps, "own_steps": f.own_steps,
                "run_s": round(self.run_seconds, 3), **totals}

    def port(self, k: int) -> int:
        """UDP port of vehicle k (0-based)."""
        return self.config.base_port + k

    @property
    def ready_line(self) -> str:
        """The line the CLI prints once every socket is bound."""
        c = self.config
        return (f"vehicle-sim ready: {c.count} vehicles on "
                f"{c.bind}:{c.base_port}..{c.base_port + c.count - 1}")

    # ---------------------------------------------------------------- async core
    async def _open(self) -> None:
        loop = asyncio.get_running_loop()
        c = self.config
        if c.tlog_dir is not None:
            c.tlog_dir.mkdir(parents=True, exist_ok=True)
        poller = self._poller = _SocketPoller()
        loop.add_reader(poller.fileno(), poller.read)
        for k, v in enumerate(self.vehicles):
            vs = _VehicleSocket(v, c.bind, c.base_port + k)
            self._sockets.append(vs)
            poller.add(vs)
            tlog = None
            if c.tlog_dir is not None:
                tlog = TlogWriter(c.tlog_dir / f"vehicle_{v.sysid}.tlog")
                self._tlogs.append(tlog)
            v.attach(vs.sock, c.outs, tlog)

    def _close(self) -> None:
        self.flight.release_all()
        loop = self._loop
        poller = self._poller
        if poller is not None:
            if loop is not None and not loop.is_closed():
                loop.remove_reader(poller.fileno())
            poller.close()
            self._poller = None
        for vs in self._sockets:
            vs.sock.close()
        self._sockets.clear()
        for v in self.vehicles:
            v.detach()
        for tl in self._tlogs:
            tl.close()
        self._tlogs.clear()

    async def run(self, on_ready: Callable[[], None] | None = None,
                  duration: float | None = None) -> None:
        """Bind every socket, call ``on_ready``, then run physics and streams until
        :meth:`request_stop` (or ``duration`` seconds). Sockets and tlogs are closed on exit."""
        self._loop = asyncio.get_running_loop()
        self._stop_event = asyncio.Event()
        try:
            await self._open()
            if on_ready is not None:
                on_ready()
            self._ready.set()
            await self._tick_loop(duration)
        finally:
            self._close()

    async def _tick_loop(self, duration: float | None) -> None:
        dt = 1.0 / self.config.physics_rate
        stop = self._stop_event
        assert stop is not None
        t0 = time.monotonic()
        next_step = t0
        vehicles = self.vehicles
        step = self.flight.step
        while not stop.is_set():
            now = time.monotonic()
            self.run_seconds = now - t0
            if duration is not None and now - t0 >= duration:
                break
            n = 0
            while next_step <= now and n < 20:
                step()
                next_step += dt
                n += 1
            self.stats.steps += n
            if next_step <= now:
                skipped = int((now - next_step) / dt) + 1
                self.stats.skipped_steps += skipped
                next_step += skipped * dt
            service_due(vehicles, time.monotonic())  # (the vehicles' clock)
            self.stats.ticks += 1
            await asyncio.sleep(max(0.0, next_step - time.monotonic()))

    def request_stop(self) -> None:
        """Ask the loop to stop (thread-safe)."""
        loop, ev = self._loop, self._stop_event
        if loop is None or ev is None:
            return
        if loop.is_closed():
            return
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is loop:
            ev.set()
        else:
            loop.call_soon_threadsafe(ev.set)

    # ---------------------------------------------------------------- thread runner
    def start(self, timeout: float = 10.0) -> Fleet:
        """Run the fleet in a background thread; returns once every socket is bound."""
        if self._thread is not None:
            raise RuntimeError("fleet already started")

        def target() -> None:
            try:
                asyncio.run(self.run())
            except BaseException as exc:  # reported to the starting thread
                self._error = exc
                self._ready.set()

        self._thread = threading.Thread(target=target, name="vehicle-sim", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise TimeoutError("vehicle-sim fleet did not become ready")
        if self._error is not None:
            raise self._error
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the background loop and wait for it; sockets and tlogs are closed."""
        if self._thread is None:
            return
        self.request_stop()
        self._thread.join(timeout)
        self._thread = None

    def call(self, fn: Callable[[], T], timeout: float = 5.0) -> T:
        """Run ``fn()`` on the fleet's loop thread and return its result (every vehicle's
        objects hold its state then: :meth:`SteadyFlight.release_all`)."""
        loop = self._loop
        if loop is None:
            return fn()
        fut: Any = asyncio.run_coroutine_threadsafe(_acall(self.flight, fn), loop)
        return fut.result(timeout)

    def __enter__(self) -> Fleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


async def _acall(flight: SteadyFlight, fn: Callable[[], T]) -> T:
    flight.release_all()  # fn sees (and may change) every vehicle's own objects
    return fn()
