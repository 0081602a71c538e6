"""Configuration: TOML files loaded into typed, validated, frozen dataclasses.

Every section is a dataclass whose fields carry their unit in ``metadata["unit"]``. The
loader rejects unknown sections and keys, wrong types and impossible values with a
:class:`~swarm_bridge.errors.ConfigError` that names the file, the key and what was
expected. Command-line flags are applied as dotted overrides (``{"flock.strategy":
"spaced"}``) before validation, so a flag is checked exactly like a file value and wins.

Frames: positions in the swarm frame are ENU metres around ``swarm.origin``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_bridge.errors import ConfigError

Matrix = tuple[tuple[float, ...], ...]


def _unit(unit: str, doc: str) -> dict[str, str]:
    return {"unit": unit, "doc": doc}


@dataclass(frozen=True)
class SwarmConfig:
    """Who is in the swarm and where its frame is."""

    id: str = field(default="default", metadata=_unit("", "swarm name, the Zenoh key segment"))
    n: int = field(default=10, metadata=_unit("", "number of vehicles"))
    seed: int = field(default=0, metadata=_unit("", "random seed of the scenario"))
    dim: int = field(default=2, metadata=_unit("", "flock dimension f: 2 (planar) or 3"))
    altitude: float = field(
        default=10.0, metadata=_unit("m", "flight altitude above the origin (planar flocks)")
    )
    origin: tuple[float, float, float] = field(
        default=(48.8566, 2.3522, 35.0),
        metadata=_unit("deg, deg, m", "swarm frame origin: latitude, longitude, WGS-84 altitude"),
    )

    def validate(self, source: str) -> None:
        if not self.id or "/" in self.id or any(ch in self.id for ch in "*$?#"):
            raise ConfigError(source, "swarm.id", "a non-empty name without / * $ ? #", self.id)
        if self.n < 1:
            raise ConfigError(source, "swarm.n", "an integer >= 1", self.n)
        if self.dim not in (2, 3):
            raise ConfigError(source, "swarm.dim", "2 or 3", self.dim)
        lat, lon, _ = self.origin
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ConfigError(source, "swarm.origin", "[lat in -90..90, lon in -180..180, alt]",
                              list(self.origin))


@dataclass(frozen=True)
class ScenarioConfig:
    """How initial states are drawn when no ``--initial`` CSV is given."""

    square: tuple[float, float] = field(
        default=(-60.0, 60.0), metadata=_unit("m", "initial positions uniform in [lo, hi]^f")
    )
    min_spacing: float = field(
        default=0.0, metadata=_unit("m", "smallest distance between two drawn initial positions")
    )

    def validate(self, source: str) -> None:
        lo, hi = self.square
        if not lo < hi:
            raise ConfigError(source, "scenario.square", "[lo, hi] with lo < hi", list(self.square))
        if self.min_spacing < 0.0:
            raise ConfigError(source, "scenario.min_spacing", "a distance >= 0", self.min_spacing)


@dataclass(frozen=True)
class FlockConfig:
    """The control law of DESIGN section 1 and its parameters."""

    strategy: str = field(default="average", metadata=_unit("", "reference strategy by name"))
    d: float = field(default=12.0, metadata=_unit("m", "desired spacing (security distance)"))
    c: float = field(default=30.0, metadata=_unit("m", "neighbourhood range, eta_i"))
    b: float = field(default=80.0, metadata=_unit("m", "range of sight, Gamma_i"))
    aggregation: bool = field(
        default=True, metadata=_unit("", "average over Gamma_i (true) or eta_i (false)")
    )
    max_accel: float = field(
        default=5.0, metadata=_unit("m/s^2", "norm limit of the command; inf turns it off")
    )
    Q: Matrix | None = field(
        default=None, metadata=_unit("", "state weight (2f x 2f); number, diagonal or matrix")
    )
    R: Matrix | None = field(
        default=None, metadata=_unit("", "input weight (f x f); number, diagonal or matrix")
    )
    Q_g: Matrix | None = field(
        default=None, metadata=_unit("", "navigation state weight; default Q")
    )
    destination: tuple[float, ...] | None = field(
        default=None, metadata=_unit("m", "navigation destination p_g, ENU (f values)")
    )
    destination_velocity: tuple[float, ...] | None = field(
        default=None, metadata=_unit("m/s", "navigation destination velocity v_g; default 0")
    )

    def validate(self, source: str, dim: int) -> None:
        for key in ("d", "c", "b"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(source, f"flock.{key}", "a finite distance > 0", value)
        if not self.d < self.c:
            raise ConfigError(source, "flock.d", f"d < c (c = {self.c})", self.d)
        if not self.c < self.b:
            raise ConfigError(source, "flock.c", f"c < b (b = {self.b})", self.c)
        if math.isnan(self.max_accel) or self.max_accel <= 0.0:
            raise ConfigError(source, "flock.max_accel", "a limit > 0 (inf for none)",
                              self.max_accel)
        for key, size in (("Q", 2 * dim), ("R", dim), ("Q_g", 2 * dim)):
            matrix = getattr(self, key)
            if matrix is not None:
                _check_weight(source, f"flock.{key}", np.array(matrix), size)
        for key in ("destination", "destination_velocity"):
            vec = getattr(self, key)
            if vec is not None:
                if len(vec) != dim:
                    raise ConfigError(source, f"flock.{key}", f"{dim} numbers (swarm.dim)",
                                      list(vec))
                if not all(math.isfinite(v) for v in vec):
                    raise ConfigError(source, f"flock.{key}", "finite numbers", list(vec))
        if self.destination_velocity is not None and self.destination is None:
            raise ConfigError(source, "flock.destination_velocity",
                              "flock.destination to be set as well",
                              list(self.destination_velocity))


@dataclass(frozen=True)
class SimConfig:
    """The numerical simulator and the run length shared by ``sim`` and ``sitl``."""

    dt: float = field(default=0.01, metadata=_unit("s", "integration step (RK4), <= 0.01"))
    duration: float = field(default=60.0, metadata=_unit("s", "length of a run"))
    sample_rate: float = field(default=20.0, metadata=_unit("Hz", "trajectory samples, >= 10"))

    def validate(self, source: str) -> None:
        if not (math.isfinite(self.dt) and 0.0 < self.dt <= 0.01):
            raise ConfigError(source, "sim.dt", "a step 0 < dt <= 0.01 s", self.dt)
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise ConfigError(source, "sim.duration", "a duration > 0 s", self.duration)
        if not (math.isfinite(self.sample_rate) and 10.0 <= self.sample_rate <= 1.0 / self.dt):
            raise ConfigError(source, "sim.sample_rate",
                              f"a rate between 10 Hz and 1/dt = {1.0 / self.dt:g} Hz",
                              self.sample_rate)


_ENDPOINT_IP = re.compile(
    r"^(?P<proto>tcp|udp|tls|quic|ws)/(?P<host>\[[0-9A-Fa-f:.%]+\]|[A-Za-z0-9_.-]+)"
    r":(?P<port>[0-9]{1,5})(?P<rest>[?#].*)?$"
)
_ENDPOINT_PATH = re.compile(r"^(unixsock-stream|unixpipe|serial|vsock)/.+$")
ZENOH_MODES = ("peer", "client", "router")


def check_endpoint(endpoint: str) -> str | None:
    """Why ``endpoint`` is not a Zenoh endpoint (``tcp/host:port``, ...), or ``None`` if it is."""
    match = _ENDPOINT_IP.match(endpoint)
    if match:
        if int(match["port"]) > 65535:
            return f"port {match['port']} is above 65535"
        return None
    if _ENDPOINT_PATH.match(endpoint):
        return None
    return ("a Zenoh endpoint PROTO/HOST:PORT with PROTO in tcp, udp, tls, quic, ws "
            "(e.g. tcp/192.168.1.10:7447), or unixsock-stream/PATH, serial/DEV")


@dataclass(frozen=True)
class ZenohConfig:
    """How the process joins the Zenoh network that carries the swarm's keys."""

    mode: str = field(default="peer", metadata=_unit("", "Zenoh mode: peer, client or router"))
    connect: tuple[str, ...] = field(
        default=(), metadata=_unit("", "endpoints to connect to, e.g. tcp/192.168.1.10:7447")
    )
    listen: tuple[str, ...] = field(
        default=(), metadata=_unit("", "endpoints to listen on, e.g. tcp/0.0.0.0:7447")
    )
    config: str = field(
        default="", metadata=_unit("", "a Zenoh json5 config file as the base; \"\" for none")
    )
    prefix: str = field(
        default="swarm", metadata=_unit("", "first key segment(s): PREFIX/<swarm>/...")
    )
    multicast_scouting: bool = field(
        default=False,
        metadata=_unit("", "discover peers by UDP multicast (off: explicit endpoints only)"),
    )
    lease: float = field(
        default=10.0,
        metadata=_unit("s", "link lease: a silent peer (no TCP close) is dropped after this"),
    )

    def validate(self, source: str) -> None:
        if self.mode not in ZENOH_MODES:
            raise ConfigError(source, "zenoh.mode", "one of " + ", ".join(ZENOH_MODES), self.mode)
        for key in ("connect", "listen"):
            for endpoint in getattr(self, key):
                problem = check_endpoint(endpoint)
                if problem is not None:
                    raise ConfigError(source, f"zenoh.{key}", problem, endpoint)
        if self.config and not Path(self.config).is_file():
            raise ConfigError(source, "zenoh.config", "an existing Zenoh json5 file", self.config)
        segments = self.prefix.split("/")
        if not self.prefix or any(not s or any(ch in s for ch in "*$?#") for s in segments):
            raise ConfigError(source, "zenoh.prefix",
                              "key segments without * $ ? # and no empty segment", self.prefix)
        if not (math.isfinite(self.lease) and 0.5 <= self.lease <= 3600.0):
            raise ConfigError(source, "zenoh.lease", "a lease 0.5 s <= lease <= 3600 s", self.lease)


AGENT_START = ("command", "immediately")
AGENT_EXIT = ("hold", "land")
AGENT_GUID_OPTIONS = ("set", "check", "ignore")


@dataclass(frozen=True)
class AgentConfig:
    """The live flock agent: control loop, link timing, take-off and exit behaviour."""

    rate: float = field(default=20.0, metadata=_unit("Hz", "control loop rate"))
    max_age: float = field(
        default=1.0, metadata=_unit("s", "neighbour states older than this are dropped")
    )
    max_extrapolation: float = field(
        default=0.5, metadata=_unit("s", "neighbour positions advanced by v * min(age, this)")
    )
    start: str = field(
        default="command",
        metadata=_unit("", "flock on the swarm command start (command) or once airborne"),
    )
    exit_action: str = field(
        default="hold", metadata=_unit("", "on exit leave the vehicle holding (hold) or land")
    )
    guid_options: str = field(
        default="set",
        metadata=_unit("", "ArduPilot GUID_OPTIONS bits 4+5 (raw accel): set, check or ignore"),
    )
    stream_rate: float = field(
        default=50.0, metadata=_unit("Hz", "GLOBAL_POSITION_INT stream rate requested, >= 20")
    )
    connect_timeout: float = field(
        default=30.0, metadata=_unit("s", "wait for the autopilot's first heartbeat")
    )
    heartbeat_timeout: float = field(
        default=3.0, metadata=_unit("s", "autopilot heartbeat silence that counts as link lost")
    )
    command_timeout: float = field(
        default=1.0, metadata=_unit("s", "wait for each COMMAND_ACK / PARAM_VALUE before a retry")
    )
    command_retries: int = field(
        default=3, metadata=_unit("", "retries of a command or parameter request")
    )
    takeoff_timeout: float = field(
        default=60.0, metadata=_unit("s", "from arming to reaching the flight altitude")
    )
    takeoff_tolerance: float = field(
        default=0.5, metadata=_unit("m", "airborne once within this of the flight altitude")
    )
    offboard_prestream: float = field(
        default=1.5, metadata=_unit("s", "PX4: setpoints streamed before OFFBOARD, > 1")
    )
    alt_kp: float = field(default=1.0, metadata=_unit("1/s^2", "altitude hold P gain"))
    alt_kd: float = field(default=2.0, metadata=_unit("1/s", "altitude hold D gain"))
    alt_max_accel: float = field(
        default=3.0, metadata=_unit("m/s^2", "altitude hold vertical acceleration limit")
    )
    sysid: int = field(
        default=0, metadata=_unit("", "vehicle sysid to fly (0 = the first autopilot heard)")
    )

    def validate(self, source: str) -> None:
        positive = ("rate", "max_age", "stream_rate", "connect_timeout", "heartbeat_timeout",
                    "command_timeout", "takeoff_timeout", "takeoff_tolerance", "alt_kp",
                    "alt_kd", "alt_max_accel")
        for key in positive:
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(source, f"agent.{key}", "a finite value > 0", value)
        if not 1.0 <= self.rate <= 200.0:
            raise ConfigError(source, "agent.rate", "a rate 1 Hz <= rate <= 200 Hz", self.rate)
        if self.stream_rate < 20.0:
            raise ConfigError(source, "agent.stream_rate", "a rate >= 20 Hz", self.stream_rate)
        if not (math.isfinite(self.max_extrapolation) and self.max_extrapolation >= 0.0):
            raise ConfigError(source, "agent.max_extrapolation", "a finite time >= 0 s",
                              self.max_extrapolation)
        if not (math.isfinite(self.offboard_prestream) and self.offboard_prestream > 1.0):
            raise ConfigError(source, "agent.offboard_prestream", "a time > 1 s (PX4 rule)",
                              self.offboard_prestream)
        for key, allowed in (("start", AGENT_START), ("exit_action", AGENT_EXIT),
                             ("guid_options", AGENT_GUID_OPTIONS)):
            if getattr(self, key) not in allowed:
                raise ConfigError(source, f"agent.{key}", "one of " + ", ".join(allowed),
                                  getattr(self, key))
        if self.command_retries < 0:
            raise ConfigError(source, "agent.command_retries", "an integer >= 0",
                              self.command_retries)
        if not 0 <= self.sysid <= 255:
            raise ConfigError(source, "agent.sysid", "a MAVLink sysid 1..255 (0 = any)",
                              self.sysid)


@dataclass(frozen=True)
class SitlConfig:
    """``swarm-bridge sitl``: how the simulated swarm is wired on one machine."""

    flavour: str = field(
        default="ardupilot",
        metadata=_unit("", "vehicle flavour: ardupilot, px4, or mixed (half each)"),
    )
    workers: int = field(
        default=0, metadata=_unit("", "agent worker processes; 0 = one per CPU core")
    )
    takeoff_timeout: float = field(
        default=90.0, metadata=_unit("s", "time for every vehicle to be airborne and ready")
    )
    tlogs: bool = field(default=True, metadata=_unit("", "write one tlog per vehicle"))
    vehicle_params: tuple[str, ...] = field(
        default=(),
        metadata=_unit("", "NAME=VALUE parameters set on every simulated vehicle at boot "
                           "(vehicle-sim --param), e.g. \"SIM_DRAG=0\""),
    )

    def validate(self, source: str) -> None:
        for item in self.vehicle_params:
            name, sep, value = item.partition("=")
            try:
                finite = math.isfinite(float(value))
            except ValueError:
                finite = False
            if not (sep and name.strip() and finite):
                raise ConfigError(source, "sitl.vehicle_params",
                                  "a list of NAME=VALUE strings with finite values", item)
        if self.flavour not in SITL_FLAVOURS:
            raise ConfigError(source, "sitl.flavour", "one of " + ", ".join(SITL_FLAVOURS),
                              self.flavour)
        if self.workers < 0:
            raise ConfigError(source, "sitl.workers", "an integer >= 0", self.workers)
        if not (math.isfinite(self.takeoff_timeout) and self.takeoff_timeout > 0.0):
            raise ConfigError(source, "sitl.takeoff_timeout", "a time > 0 s",
                              self.takeoff_timeout)


SITL_FLAVOURS = ("ardupilot", "px4", "mixed")


@dataclass(frozen=True)
class SafetyConfig:
    """The barrier-certificate safety filter applied after the command limit (issue 5).

    Decentralised barrier certificates for double integrators (Wang, Ames and Egerstedt,
    IEEE T-RO 2017): one small QP per agent per tick; see :mod:`swarm_bridge.flock.safety`.
    """

    enabled: bool = field(default=False, metadata=_unit("", "apply the safety filter"))
    distance: float = field(
        default=0.0, metadata=_unit("m", "safety distance Ds between agents; 0 means d / 2")
    )
    max_accel: float = field(
        default=0.0,
        metadata=_unit("m/s^2", "norm bound of the filtered command; 0 means flock.max_accel"),
    )
    speed_limit: float = field(
        default=math.inf, metadata=_unit("m/s", "speed barrier |v| <= limit; inf turns it off")
    )
    gamma: float = field(
        default=0.01, metadata=_unit("s/m^2", "gain of the pairwise and geofence barriers")
    )
    gamma_speed: float = field(
        default=1.0, metadata=_unit("1/s", "gain of the speed barrier")
    )
    geofence_box: tuple[float, float, float, float] | None = field(
        default=None, metadata=_unit("m", "ENU box [east_min, east_max, north_min, north_max]")
    )
    geofence_circle: tuple[float, float, float] | None = field(
        default=None, metadata=_unit("m", "ENU circle [east, north, radius]")
    )
    sides: int = field(
        default=16, metadata=_unit("", "polygon sides of the inscribed acceleration bound (>= 4)")
    )
    brake_ratio: float = field(
        default=0.5,
        metadata=_unit("", "braking the barriers assume, as a share of the bound (0 < r <= 1)"),
    )
    margin: float = field(
        default=0.25,
        metadata=_unit("m", "extra distance the pairwise barriers keep beyond Ds (absorbs the "
                            "control tick and squeezed ticks)"),
    )
    solver: str = field(
        default="clarabel", metadata=_unit("", "QP solver: clarabel, or any qpsolvers name")
    )

    def safety_distance(self, flock: FlockConfig) -> float:
        """The safety distance Ds in m: ``distance``, or d / 2 where it is 0."""
        return self.distance or 0.5 * flock.d

    def validate(self, source: str, flock: FlockConfig) -> None:
        if not (math.isfinite(self.distance) and 0.0 <= self.distance < flock.d):
            raise ConfigError(source, "safety.distance", f"0 <= Ds < d (d = {flock.d})",
                              self.distance)
        if not (math.isfinite(self.max_accel) and self.max_accel >= 0.0):
            raise ConfigError(source, "safety.max_accel",
                              "a finite bound >= 0 (0: flock.max_accel)", self.max_accel)
        if self.enabled and self.max_accel == 0.0 and math.isinf(flock.max_accel):
            raise ConfigError(source, "safety.max_accel",
                              "a finite bound when flock.max_accel is inf", self.max_accel)
        if math.isnan(self.speed_limit) or self.speed_limit <= 0.0:
            raise ConfigError(source, "safety.speed_limit", "a speed > 0 (inf for none)",
                              self.speed_limit)
        for key in ("gamma", "gamma_speed"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(source, f"safety.{key}", "a finite gain > 0", value)
        if self.geofence_box is not None:
            e0, e1, n0, n1 = self.geofence_box
            if not (all(math.isfinite(v) for v in self.geofence_box) and e0 < e1 and n0 < n1):
                raise ConfigError(source, "safety.geofence_box",
                                  "[east_min < east_max, north_min < north_max]",
                                  list(self.geofence_box))
        if self.geofence_circle is not None and not (
                all(math.isfinite(v) for v in self.geofence_circle)
                and self.geofence_circle[2] > 0.0):
            raise ConfigError(source, "safety.geofence_circle", "[east, north, radius > 0]",
                              list(self.geofence_circle))
        if self.sides < 4:
            raise ConfigError(source, "safety.sides", "an integer >= 4", self.sides)
        if not (math.isfinite(self.margin) and self.margin >= 0.0
                and self.safety_distance(flock) + self.margin < flock.d):
            raise ConfigError(source, "safety.margin", "0 <= margin < d - Ds", self.margin)
        if not 0.0 < self.brake_ratio <= 1.0:
            raise ConfigError(source, "safety.brake_ratio", "0 < ratio <= 1", self.brake_ratio)
        if self.solver != "clarabel":
            import qpsolvers

            if self.solver not in qpsolvers.available_solvers:
                raise ConfigError(source, "safety.solver",
                                  "one of " + ", ".join(["clarabel", *qpsolvers.available_solvers]),
                                  self.solver)


@dataclass(frozen=True)
class OlfatiSaberConfig:
    """Parameters of the ``olfati-saber`` strategy (Olfati-Saber, IEEE TAC 2006).

    The lattice distance is ``flock.d`` and the interaction range ``r = r_ratio d``;
    sigma-norm quantities (a, b) are in the paper's sigma-norm units.
    """

    epsilon: float = field(default=0.1, metadata=_unit("1/m", "sigma-norm parameter"))
    a: float = field(default=5.0, metadata=_unit("m/s^2", "action function phi: a"))
    b: float = field(default=5.0, metadata=_unit("m/s^2", "action function phi: b (0 < a <= b)"))
    h: float = field(default=0.2, metadata=_unit("", "bump function parameter of phi_alpha"))
    r_ratio: float = field(default=1.2, metadata=_unit("", "interaction range r / d (kappa)"))
    gamma_agent: str = field(
        default="destination",
        metadata=_unit("", "destination: algorithm 2 when flock.destination is set; off: "
                           "algorithm 1 always"),
    )
    c1: float = field(default=0.2, metadata=_unit("1/s^2", "gamma agent position gain"))
    c2: float = field(default=0.894, metadata=_unit("1/s", "gamma agent velocity gain"))

    def validate(self, source: str) -> None:
        for key in ("epsilon", "a", "b", "c1", "c2"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(source, f"olfati_saber.{key}", "a finite value > 0", value)
        if self.a > self.b:
            raise ConfigError(source, "olfati_saber.a", f"0 < a <= b (b = {self.b})", self.a)
        if not 0.0 <= self.h < 1.0:
            raise ConfigError(source, "olfati_saber.h", "0 <= h < 1", self.h)
        if not (math.isfinite(self.r_ratio) and self.r_ratio > 1.0):
            raise ConfigError(source, "olfati_saber.r_ratio", "a ratio > 1", self.r_ratio)
        if self.gamma_agent not in ("destination", "off"):
            raise ConfigError(source, "olfati_saber.gamma_agent", "destination or off",
                              self.gamma_agent)


@dataclass(frozen=True)
class SpacedConfig:
    """Parameters of the ``spaced`` strategy (see :mod:`swarm_bridge.flock.spaced`).

    Distances are multiples of ``flock.d``, angles in degrees.
    """

    shell_full: float = field(
        default=1.1, metadata=_unit("d", "shell neighbours count fully below this distance")
    )
    shell: float = field(
        default=1.3, metadata=_unit("d", "outer radius of the shell (weight fades to 0)")
    )
    approach_speed: float = field(
        default=6.0, metadata=_unit("m/s", "speed toward uncovered agents and the destination")
    )
    embedded_approach_speed: float = field(
        default=1.5,
        metadata=_unit("m/s", "the same for an agent that has shell neighbours (sub-flocks)"),
    )
    approach_ramp: float = field(
        default=1.0, metadata=_unit("d", "distance beyond the shell over which it ramps up")
    )
    anchor: float = field(
        default=0.5,
        metadata=_unit("", "weight of the anchor velocity (rest, or navigation) against the "
                           "shell's weights"),
    )
    goal_ramp: float = field(
        default=2.0, metadata=_unit("d", "the navigation speed ramps down within this distance")
    )
    coordination: float = field(
        default=3.0, metadata=_unit("", "the spring and consensus sums are divided by this")
    )
    shift_limit: float = field(
        default=0.25, metadata=_unit("d", "largest norm of the spring's position shift")
    )

    def validate(self, source: str) -> None:
        if not 1.0 <= self.shell_full < self.shell <= 1.7:
            raise ConfigError(source, "spaced.shell", "1 <= shell_full < shell <= 1.7 (x d)",
                              [self.shell_full, self.shell])
        for key in ("approach_speed", "embedded_approach_speed", "approach_ramp", "goal_ramp",
                    "shift_limit", "coordination"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(source, f"spaced.{key}", "a finite value > 0", value)
        if not (math.isfinite(self.anchor) and self.anchor > 0.0):
            raise ConfigError(source, "spaced.anchor", "a finite weight > 0", self.anchor)


@dataclass(frozen=True)
class Config:
    """The whole configuration; one attribute per TOML section."""

    swarm: SwarmConfig = SwarmConfig()
    scenario: ScenarioConfig = ScenarioConfig()
    flock: FlockConfig = FlockConfig()
    sim: SimConfig = SimConfig()
    zenoh: ZenohConfig = ZenohConfig()
    agent: AgentConfig = AgentConfig()
    sitl: SitlConfig = SitlConfig()
    safety: SafetyConfig = SafetyConfig()
    olfati_saber: OlfatiSaberConfig = OlfatiSaberConfig()
    spaced: SpacedConfig = SpacedConfig()
    source: str = "defaults"

    def validate(self) -> None:
        """Check every section and the rules that cross sections."""
        self.swarm.validate(self.source)
        self.scenario.validate(self.source)
        self.flock.validate(self.source, self.swarm.dim)
        self.sim.validate(self.source)
        self.zenoh.validate(self.source)
        self.sitl.validate(self.source)
        self.agent.validate(self.source)
        self.safety.validate(self.source, self.flock)
        self.olfati_saber.validate(self.source)
        self.spaced.validate(self.source)
        from swarm_bridge.flock.strategies import strategy_names

        if self.flock.strategy not in strategy_names():
            raise ConfigError(self.source, "flock.strategy",
                              "one of " + ", ".join(strategy_names()), self.flock.strategy)


SECTIONS: dict[str, type] = {
    name: hint for name, hint in typing.get_type_hints(Config).items() if name != "source"
}


def load_config(path: str | Path | None = None,
                overrides: Mapping[str, Any] | None = None) -> Config:
    """Load and validate a configuration.

    Parameters
    ----------
    path:
        A TOML file, or ``None`` for the defaults.
    overrides:
        Dotted keys (``"flock.strategy"``) to values, e.g. from command-line flags; they
        win over the file and are validated like it. ``None`` values are ignored.

    Raises
    ------
    ConfigError
        Naming the file (or ``command line``), the key and what was expected.
    """
    source = "defaults"
    data: dict[str, Any] = {}
    if path is not None:
        source = str(path)
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(source, "(file)", "an existing TOML file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(source, "(file)", f"valid TOML ({exc})") from None
    override_keys: set[str] = set()
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        section, _, key = dotted.partition(".")
        data.setdefault(section, {})[key] = value
        override_keys.add(dotted)

    def where(key: str) -> str:
        return "command line" if key in override_keys else source

    sections: dict[str, Any] = {}
    for name, table in data.items():
        if name not in SECTIONS:
            raise ConfigError(source, name, "a section among " + ", ".join(sorted(SECTIONS)))
        if not isinstance(table, dict):
            raise ConfigError(source, name, "a table [" + name + "]", table)
        sections[name] = _build_section(SECTIONS[name], name, table, where)
    config = Config(**sections, source=source)
    try:
        config.validate()
    except ConfigError as exc:
        if exc.key in override_keys:
            raise ConfigError("command line", exc.key, exc.expected, exc.got) from None
        raise
    return config


def _build_section(cls: type, name: str, table: Mapping[str, Any], where: Any) -> Any:
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, raw in table.items():
        dotted = f"{name}.{key}"
        if key not in known:
            raise ConfigError(where(dotted), dotted, "a key among " + ", ".join(sorted(known)))
        values[key] = _coerce(hints[key], raw, where(dotted), dotted)
    return cls(**values)


def _coerce(hint: Any, raw: Any, source: str, key: str) -> Any:
    """Convert a TOML value to the field's type, or raise ConfigError."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and (raw is None or raw == "none"):
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], raw, source, key)
    if hint is Matrix:
        return _coerce_matrix(raw, source, key)
    if hint is bool:
        if isinstance(raw, bool):
            return raw
        raise ConfigError(source, key, "true or false", raw)
    if hint is int:
        if isinstance(raw, int) and not isinstance(raw, bool):
            return raw
        raise ConfigError(source, key, "an integer", raw)
    if hint is float:
        return _coerce_float(raw, source, key)
    if hint is str:
        if isinstance(raw, str):
            return raw
        raise ConfigError(source, key, "a string", raw)
    if origin is tuple:
        if not isinstance(raw, list | tuple):
            raise ConfigError(source, key, "a list", raw)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], item, source, key) for item in raw)
        if len(raw) != len(args):
            raise ConfigError(source, key, f"a list of {len(args)} values", raw)
        return tuple(_coerce(a, item, source, key) for a, item in zip(args, raw, strict=True))
    raise TypeError(f"config field {key} has an unsupported type {hint!r}")


def _coerce_float(raw: Any, source: str, key: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float | str):
        raise ConfigError(source, key, "a number", raw)
    if isinstance(raw, str):
        if raw.strip().lower() not in ("inf", "+inf", "infinity"):
            raise ConfigError(source, key, "a number (or \"inf\")", raw)
        return math.inf
    value = float(raw)
    if math.isnan(value):
        raise ConfigError(source, key, "a number, not NaN", raw)
    return value


def _coerce_matrix(raw: Any, source: str, key: str) -> Matrix:
    """A weight given as a number (times I), a diagonal list, or a full matrix.

    A number or diagonal is stored as a 1x1 or 1xn row and expanded by :func:`weight_matrix`.
    """
    if isinstance(raw, int | float) and not isinstance(raw, bool):
        return ((_coerce_float(raw, source, key),),)
    if isinstance(raw, list) and raw and all(isinstance(r, list) for r in raw):
        rows = tuple(tuple(_coerce_float(v, source, key) for v in row) for row in raw)
        if len({len(r) for r in rows}) != 1 or len(rows) != len(rows[0]):
            raise ConfigError(source, key, "a square matrix", raw)
        return rows
    if isinstance(raw, list) and raw:
        return (tuple(_coerce_float(v, source, key) for v in raw),)
    raise ConfigError(source, key, "a number, a diagonal list or a square matrix", raw)


def weight_matrix(spec: Matrix | None, size: int) -> np.ndarray:
    """Expand a weight spec (number, diagonal row, or full matrix) to a size x size array.

    ``None`` gives the identity.
    """
    if spec is None:
        return np.eye(size)
    arr = np.array(spec, dtype=float)
    if arr.shape == (1, 1):
        return float(arr[0, 0]) * np.eye(size)
    if arr.shape == (1, size):
        return np.diag(arr[0])
    return arr


def _check_weight(source: str, key: str, arr: np.ndarray, size: int) -> None:
    """A weight must be symmetric positive definite (paper, eq. 4)."""
    shapes = {(1, 1), (1, size), (size, size)}
    if arr.shape not in shapes:
        raise ConfigError(source, key,
                          f"a number, {size} diagonal values or a {size}x{size} matrix",
                          arr.tolist())
    full = weight_matrix(tuple(map(tuple, arr.tolist())), size)
    if not np.all(np.isfinite(full)):
        raise ConfigError(source, key, "finite values", arr.tolist())
    if not np.allclose(full, full.T):
        raise ConfigError(source, key, "a symmetric matrix", arr.tolist())
    if not np.all(np.linalg.eigvalsh(full) > 0.0):
        raise ConfigError(source, key, "a positive definite matrix", arr.tolist())
