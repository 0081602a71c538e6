"""Helpers for tests and benchmarks that talk to simulated vehicles over real UDP.

:func:`free_udp_ports` finds a block of consecutive free UDP ports; :class:`Client` is a
thin raw-pymavlink GCS (``udpout:`` connection, source system 255 by default) with
waits that fail loudly; :func:`running_fleet` and :class:`VehiclePool` give each test of
a module a fresh vehicle of one shared fleet; :class:`SimProcess` runs ``vehicle-sim`` as
a child process (what the pytest plugin's fixtures use).
"""

from __future__ import annotations

import contextlib
import math
import random
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from vehicle_sim.fleet import Fleet, FleetConfig
from vehicle_sim.vehicle import Vehicle

TEST_BOOT_TIME = 0.0
"""s of boot the test helpers give a vehicle (SIM_BOOT_TIME): ready at once, unless a test
asks for the firmware's boot."""
_REPLIES = frozenset({"COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE", "MISSION_COUNT", "MISSION_ACK",
                      "AUTOPILOT_VERSION", "TIMESYNC", "MESSAGE_INTERVAL", "HOME_POSITION"})


def free_udp_ports(n: int, host: str = "127.0.0.1", tries: int = 200) -> int:
    """First port of ``n`` consecutive UDP ports that are free on ``host`` right now."""
    rng = random.Random()
    for _ in range(tries):
        base = rng.randrange(20000, 60000 - n)
        socks: list[socket.socket] = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, base + k))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return base
    raise RuntimeError(f"no block of {n} free UDP ports found")


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class Client:
    """A raw pymavlink GCS connected to one vehicle at ``udpout:host:port``."""

    def __init__(self, port: int, host: str = "127.0.0.1", source_system: int = 255,
                 source_component: int = 190, target_system: int = 1) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:{host}:{port}",
                                               source_system=source_system,
                                               source_component=source_component)
        self.target_system = target_system
        self._backlog: deque[Any] = deque(maxlen=500)
        self.heartbeat()

    @property
    def mav(self) -> Any:
        """The connection's encoder: pymavlink replaces it with a MAVLink 2 one once the
        vehicle's first MAVLink 2 packet arrives (a kept reference would stay MAVLink 1 and
        drop extension fields such as ``mission_type``)."""
        return self.conn.mav

    def close(self) -> None:
        """Close the socket."""
        with contextlib.suppress(OSError):
            self.conn.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def heartbeat(self) -> None:
        """Send a GCS HEARTBEAT."""
        self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def send_raw(self, data: bytes) -> None:
        """Send bytes as one datagram."""
        self.conn.write(data)

    def drain(self) -> None:
        """Drop everything received so far."""
        self._backlog.clear()
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def catch_up(self) -> None:
        """Read everything received so far, keeping the replies: before a request, so that
        its answer does not arrive at a socket buffer full of stream messages (PX4's
        onboard link streams about 270 messages a second, and a client that slept for a
        second or two would have the answer dropped by the kernel)."""
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            if msg.get_type() in _REPLIES:
                self._backlog.append(msg)

    def wait(self, mtype: str | list[str], timeout: float = 5.0,
             cond: Callable[[Any], bool] | None = None) -> Any:
        """Next message of ``mtype`` (satisfying ``cond``); AssertionError on timeout.

        Replies (COMMAND_ACK, STATUSTEXT, PARAM_VALUE, ...) that arrived while waiting
        for something else are kept and searched first; stream messages are always fresh.
        """
        types = {mtype} if isinstance(mtype, str) else set(mtype)
        for i, msg in enumerate(self._backlog):
            if msg.get_type() in types and (cond is None or cond(msg)):
                del self._backlog[i]
                return msg
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {mtype} within {timeout} s")
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.5))
            if msg is None:
                continue
            t = msg.get_type()
            if t in types and (cond is None or cond(msg)):
                return msg
            if t in _REPLIES:
                self._backlog.append(msg)

    def collect(self, seconds: float, mtype: str | list[str] | None = None) -> list[Any]:
        """Every message (of ``mtype``) received during ``seconds``."""
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=mtype, blocking=True, timeout=min(left, 0.2))
            if msg is not None:
                out.append(msg)
        return out

    def command(self, command: int, *params: float, timeout: float = 5.0) -> int:
        """COMMAND_LONG with up to 7 params; returns the COMMAND_ACK result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.catch_up()
        self.mav.command_long_send(self.target_system, 1, command, 0, *p)
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == command)
        return int(ack.result)

    def command_int(self, command: int, frame: int, params: tuple[float, float, float, float],
                    x: int, y: int, z: float, timeout: float = 5.0) -> int:
        """COMMAND_INT; returns the COMMAND_ACK result."""
        self.catch_up()
        self.mav.command_int_send(self.target_system, 1, frame, command, 0, 0, *params, x, y, z)
        ack = self.wait("COMMAND_ACK", timeout, lambda m: m.command == command)
        return int(ack.result)

    def set_mode_ardupilot(self, custom_mode: int) -> int:
        """MAV_CMD_DO_SET_MODE with a Copter mode number; returns the ACK result."""
        return self.command(mavlink.MAV_CMD_DO_SET_MODE,
                            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)

    def set_mode_px4(self, main: int, sub: int = 0) -> int:
        """MAV_CMD_DO_SET_MODE with a PX4 main/sub mode; returns the ACK result."""
        return self.command(mavlink.MAV_CMD_DO_SET_MODE,
                            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def arm(self, force: bool = False) -> int:
        """Arm (optionally forced); returns the ACK result."""
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989 if force else 0)

    def disarm(self, force: bool = False) -> int:
        """Disarm (optionally forced); returns the ACK result."""
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def param_set(self, name: str, value: float, ptype: int = mavlink.MAV_PARAM_TYPE_REAL32,
                  bytewise: bool = False, timeout: float = 5.0) -> Any:
        """PARAM_SET; returns the PARAM_VALUE echo. ``bytewise`` encodes ints as PX4 does."""
        wire = value
        if bytewise and ptype != mavlink.MAV_PARAM_TYPE_REAL32:
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        self.catch_up()
        self.mav.param_set_send(self.target_system, 1, name.encode(), wire, ptype)
        return self.wait("PARAM_VALUE", timeout, lambda m: m.param_id == name)

    def param_get(self, name: str, timeout: float = 5.0) -> Any:
        """PARAM_REQUEST_READ by name; returns the PARAM_VALUE."""
        self.catch_up()
        self.mav.param_request_read_send(self.target_system, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", timeout, lambda m: m.param_id == name)

    def set_interval(self, msg_id: int, hz: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL at ``hz`` (0 = off); returns the ACK result."""
        interval = -1 if hz <= 0 else 1e6 / hz
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)

    def accel_setpoint(self, afx: float, afy: float, afz: float,
                       frame: int = mavlink.MAV_FRAME_LOCAL_NED, type_mask: int = 3135) -> None:
        """SET_POSITION_TARGET_LOCAL_NED with an acceleration (m/s^2, NED)."""
        self.mav.set_position_target_local_ned_send(0, self.target_system, 1, frame, type_mask,
                                                    0, 0, 0, 0, 0, 0, afx, afy, afz, 0, 0)

    def setpoint(self, type_mask: int, pos: tuple[float, float, float] = (0, 0, 0),
                 vel: tuple[float, float, float] = (0, 0, 0),
                 acc: tuple[float, float, float] = (0, 0, 0),
                 frame: int = mavlink.MAV_FRAME_LOCAL_NED, yaw: float = 0.0,
                 yaw_rate: float = 0.0) -> None:
        """SET_POSITION_TARGET_LOCAL_NED with every field (NED, SI)."""
        self.mav.set_position_target_local_ned_send(0, self.target_system, 1, frame, type_mask,
                                                    *pos, *vel, *acc, yaw, yaw_rate)

    def relative_alt(self, timeout: float = 3.0) -> float:
        """Altitude above home (m) from the next GLOBAL_POSITION_INT."""
        return self.wait("GLOBAL_POSITION_INT", timeout).relative_alt / 1000.0

    def wait_alt(self, alt: float, timeout: float = 15.0, tol: float = 0.3) -> float:
        """Wait until GLOBAL_POSITION_INT.relative_alt is within ``tol`` of ``alt`` (m)."""
        msg = self.wait("GLOBAL_POSITION_INT", timeout,
                        lambda m: math.isclose(m.relative_alt / 1000.0, alt, abs_tol=tol))
        return msg.relative_alt / 1000.0


@contextlib.contextmanager
def running_fleet(count: int, flavour: str, sysid_base: int = 1,
                  boot_time: float = TEST_BOOT_TIME, **config: Any) -> Iterator[Fleet]:
    """``count`` vehicles on free ports, running in a background thread, stopped on exit;
    ``boot_time`` s before they can arm (SIM_BOOT_TIME, unless ``params`` sets it);
    ``config`` holds further :class:`FleetConfig` fields."""
    config["params"] = {"SIM_BOOT_TIME": boot_time, **config.get("params", {})}
    fleet = Fleet(FleetConfig(count=count, base_port=free_udp_ports(count), flavour=flavour,
                              sysid_base=sysid_base, **config))
    fleet.start()
    try:
        yield fleet
    finally:
        fleet.stop()


class VehiclePool:
    """Hands out the vehicles of a running fleet, a fresh one to each caller."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._next = 0

    @contextlib.contextmanager
    def client(self, position_hz: float | None = 20.0) -> Iterator[tuple[Client, Vehicle]]:
        """The next unused vehicle and a client connected to it, with GLOBAL_POSITION_INT at
        ``position_hz`` (``None``: the flavour's default streams); closed on exit."""
        k = self._next
        self._next += 1
        if k >= len(self.fleet.vehicles):
            raise RuntimeError(f"only {len(self.fleet.vehicles)} vehicles in the pool")
        vehicle = self.fleet.vehicles[k]
        client = Client(self.fleet.port(k), target_system=vehicle.sysid)
        try:
            if position_hz is not None:
                result = client.set_interval(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                             position_hz)
                if result != mavlink.MAV_RESULT_ACCEPTED:
                    raise RuntimeError(f"vehicle {vehicle.sysid} refused the stream: {result}")
            yield client, vehicle
        finally:
            client.close()


@dataclass(frozen=True)
class SimVehicle:
    """One vehicle of a :class:`SimProcess`: connect a client with ``connection``."""

    connection: str  # "udpout:127.0.0.1:<port>", as pymavlink, MAVSDK or DroneKit take it
    port: int
    sysid: int
    flavour: str


class SimProcess:
    """``vehicle-sim`` as a child process: ``count`` vehicles of ``flavour`` on free ports.

    ``params`` are set on every vehicle at boot (``--param NAME=VALUE``; an unknown name
    makes :meth:`start` raise with vehicle-sim's message); ``args`` are further
    command-line arguments (``("--home", "LAT,LON,ALT")``); ``boot_time`` is
    ``--boot-time`` (s before a vehicle can arm; a ``SIM_BOOT_TIME`` param replaces it).
    :meth:`stop` (or leaving the ``with`` block) terminates it and waits; it never leaves
    the process behind.
    """

    def __init__(self, count: int = 1, flavour: str = "ardupilot", sysid_base: int = 1,
                 host: str = "127.0.0.1", args: tuple[str, ...] = (),
                 boot_time: float = TEST_BOOT_TIME, **params: float) -> None:
        self.count = count
        self.boot_time = boot_time
        self.args = args
        self.flavour = flavour
        self.sysid_base = sysid_base
        self.host = host
        self.params = params
        self.proc: subprocess.Popen[bytes] | None = None
        self.vehicles: list[SimVehicle] = []
        self._dir = tempfile.TemporaryDirectory(prefix="vehicle-sim-")

    def start(self, timeout: float = 30.0, tries: int = 3) -> list[SimVehicle]:
        """Start and wait for the ready line; returns the vehicles."""
        for attempt in range(tries):
            base = free_udp_ports(self.count, self.host)
            error = self._launch(base, timeout)
            if error is None:
                self.vehicles = [
                    SimVehicle(f"udpout:{self.host}:{base + k}", base + k, self.sysid_base + k,
                               self.flavour) for k in range(self.count)]
                return self.vehicles
            if "in use" not in error or attempt == tries - 1:
                raise RuntimeError(f"vehicle-sim did not start: {error}")
        raise AssertionError("unreachable")

    def _launch(self, base: int, timeout: float) -> str | None:
        out = Path(self._dir.name) / "stdout"
        err = Path(self._dir.name) / "stderr"
        argv = [sys.executable, "-m", "vehicle_sim", "--count", str(self.count),
                "--base-port", str(base), "--sysid-base", str(self.sysid_base),
                "--flavour", self.flavour, "--bind", self.host, *self.args]
        if "SIM_BOOT_TIME" not in self.params:
            argv += ["--boot-time", f"{self.boot_time:g}"]
        for name, value in self.params.items():
            argv += ["--param", f"{name}={value}"]
        with out.open("wb") as fo, err.open("wb") as fe:
            self.proc = subprocess.Popen(argv, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if b"vehicle-sim ready" in out.read_bytes():
                return None
            if self.proc.poll() is not None:
                self.proc = None
                return err.read_text(errors="replace").strip() or "exited"
            time.sleep(0.05)
        self.stop()
        return f"no ready line within {timeout} s"

    def stop(self, timeout: float = 10.0) -> None:
        """Terminate the process (SIGTERM, then SIGKILL) and wait for it."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout)

    def close(self) -> None:
        """Stop and remove the temporary output files."""
        self.stop()
        self._dir.cleanup()

    def __enter__(self) -> list[SimVehicle]:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
