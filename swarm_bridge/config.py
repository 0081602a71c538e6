"""Configuration loader: TOML files into the typed, frozen sections that live beside their code.

Each section is a :class:`msgspec.Struct` defined where the code it configures lives
(``[flock]`` and ``[safety]`` in :mod:`swarm_bridge.flock.params`, the strategies'
sections in their modules, ``[zenoh]`` in
:mod:`swarm_bridge.share.params`, ``[agent]`` in :mod:`swarm_bridge.agent.params`, ``[sitl]``
in :mod:`swarm_bridge.sitl.params`, ``[mavlink]`` in :mod:`swarm_bridge.keys.params`,
``[swarm]``, ``[scenario]`` and ``[sim]`` in :mod:`swarm_bridge.run_params`). This module
only assembles them into :class:`Config` and loads a file:

1. read the TOML and apply the dotted overrides (``{"flock.strategy": "spaced"}``, from
   command-line flags), so that a flag is checked exactly like a file value and wins;
2. convert with msgspec (strict: a key, type or constraint it refuses comes back with its
   path, ``$.flock.d``), accepting an integer or the string ``"inf"`` where a float is
   expected;
3. check the rules that need more than one key (d < c < b, Ds below d, weights sized by
   ``swarm.dim``, ...);

and every refusal is a :class:`~swarm_bridge.errors.ConfigError` naming the file (or
``command line``), the key, what was expected and what was given.

Why msgspec rather than pydantic: it is small (one C extension, no dependencies), strict by
default (no silent ``"12"`` -> 12.0 or ``1`` -> ``true``), puts constraints on the type
(``Annotated[float, Meta(gt=0)]``), refuses unknown keys per struct, and reports one error
with a path that maps directly to our dotted key.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from msgspec import inspect as mi

import mavsign
from swarm_bridge.agent.params import AgentConfig
from swarm_bridge.errors import ConfigError
from swarm_bridge.flock.obstacles import ObstacleConfig, triples
from swarm_bridge.flock.olfati_saber import OlfatiSaberConfig
from swarm_bridge.flock.params import FlockConfig, SafetyConfig, Weight, weight_matrix
from swarm_bridge.flock.spaced import SpacedConfig
from swarm_bridge.flock.strategies import strategy_names
from swarm_bridge.keys.params import MavlinkConfig
from swarm_bridge.run_params import ScenarioConfig, SimConfig, SwarmConfig
from swarm_bridge.section import Section
from swarm_bridge.share.params import ShareConfig, ZenohConfig, check_endpoint
from swarm_bridge.sitl.params import SitlConfig


class Config(Section):
    """The whole configuration; one attribute per TOML section (``obstacle``: the
    ``[[obstacle]]`` tables in file order), and the file it came from."""

    swarm: SwarmConfig = msgspec.field(default_factory=SwarmConfig)
    scenario: ScenarioConfig = msgspec.field(default_factory=ScenarioConfig)
    flock: FlockConfig = msgspec.field(default_factory=FlockConfig)
    sim: SimConfig = msgspec.field(default_factory=SimConfig)
    zenoh: ZenohConfig = msgspec.field(default_factory=ZenohConfig)
    share: ShareConfig = msgspec.field(default_factory=ShareConfig)
    agent: AgentConfig = msgspec.field(default_factory=AgentConfig)
    sitl: SitlConfig = msgspec.field(default_factory=SitlConfig)
    safety: SafetyConfig = msgspec.field(default_factory=SafetyConfig)
    olfati_saber: OlfatiSaberConfig = msgspec.field(default_factory=OlfatiSaberConfig)
    spaced: SpacedConfig = msgspec.field(default_factory=SpacedConfig)
    obstacle: tuple[ObstacleConfig, ...] = ()
    mavlink: MavlinkConfig = msgspec.field(default_factory=MavlinkConfig)
    source: str = "defaults"

    @property
    def obstacles(self) -> tuple[tuple[float, float, float], ...]:
        """The obstacles as ``(east, north, radius)`` triples, m, swarm ENU."""
        return triples(self.obstacle)

    @property
    def altitude_bounds(self) -> tuple[float, float] | None:
        """``(swarm.min_altitude, swarm.max_altitude)``, m ENU up, for a 3-D flock (the
        safety filter's floor and ceiling); ``None`` for a planar one (altitude held)."""
        if self.swarm.dim != 3:
            return None
        return self.swarm.min_altitude, self.swarm.max_altitude

    @property
    def initial_altitudes(self) -> tuple[float, float]:
        """The range (m, ENU up) of a 3-D flock's drawn initial altitudes:
        ``scenario.altitudes``, else the altitude bounds."""
        return self.scenario.altitudes or (self.swarm.min_altitude, self.swarm.max_altitude)


SECTIONS: tuple[str, ...] = tuple(f.name for f in msgspec.structs.fields(Config)
                                  if f.name != "source")
INFINITY = ("inf", "+inf", "infinity")
"""Spellings of infinity accepted as a string where a float is expected."""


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
        table = data.setdefault(section, {})
        if isinstance(table, dict):
            table[key] = value
        override_keys.add(dotted)
    for name, table in data.items():
        if name not in SECTIONS:
            raise ConfigError(source, name, "a section among " + ", ".join(sorted(SECTIONS)))
        if name == "obstacle":
            if not (isinstance(table, list) and all(isinstance(t, dict) for t in table)):
                raise ConfigError(source, name, "[[obstacle]] tables", table)
        elif not isinstance(table, dict):
            raise ConfigError(source, name, "a table [" + name + "]", table)
    try:
        config = _convert(data, source)
        check_rules(config)
    except ConfigError as exc:
        if exc.key in override_keys:
            raise ConfigError("command line", exc.key, exc.expected, exc.got) from None
        raise
    return config


# ---------------------------------------------------------------------- msgspec's errors
_CONFIG_TYPE = mi.type_info(Config)
_AT = re.compile(r"^(?P<what>.*) - at `\$(?P<path>[^`]*)`$", re.DOTALL)
_WRONG_TYPE = re.compile(r"^Expected `(?P<types>[^`]+)`, got `[^`]+`$")
_UNKNOWN = re.compile(r"^Object contains unknown field `(?P<name>[^`]+)`$")
_LENGTH = re.compile(r"^Expected `array` of length (?P<n>\d+)")
_TYPE_WORDS = {"float": 'a number (or "inf")', "int": "an integer", "bool": "true or false",
               "str": "a string", "array": "a list", "object": "a table"}


def _convert(data: dict[str, Any], source: str) -> Config:
    """The sections of ``data`` converted by msgspec, its refusal as a ConfigError."""
    data = _numbers(data, _CONFIG_TYPE)
    try:
        return msgspec.convert({**data, "source": source}, Config)
    except msgspec.ValidationError as exc:
        raise _translate(exc, data, source) from None


def _translate(exc: msgspec.ValidationError, data: Mapping[str, Any],
               source: str) -> ConfigError:
    """msgspec's ``Expected `float` > 0.0 - at `$.flock.d``` as our ConfigError."""
    match = _AT.match(str(exc))
    if match is None:
        return ConfigError(source, "(file)", str(exc))
    what = match["what"]
    path: list[str | int] = [name or int(index) for name, index in
                             re.findall(r"\.([^.\[]+)|\[(\d+)\]", match["path"])]
    unknown = _UNKNOWN.match(what)
    if path[:1] == ["obstacle"] and len(path) > 1:
        item = f"obstacle[{path[1]}]"  # one table of the [[obstacle]] array
        if unknown:
            known = sorted(f.name for f in msgspec.structs.fields(ObstacleConfig))
            return ConfigError(source, f"{item}.{unknown['name']}",
                               "a key among " + ", ".join(known))
        phrase, _, _ = _walk(path)
        return ConfigError(source, ".".join([item, *map(str, path[2:3])]),
                           phrase or what.removeprefix("Expected "), _raw(data, path[:3]))
    if unknown:
        section = str(path[0])
        known = sorted(f.name for f in msgspec.structs.fields(_section_type(section)))
        return ConfigError(source, f"{section}.{unknown['name']}",
                           "a key among " + ", ".join(known))
    key = ".".join(str(p) for p in path[:2])
    phrase, leaf, given = _walk(path)
    got = _raw(data, path[:given])
    wrong_type = _WRONG_TYPE.match(what)
    if wrong_type:
        if phrase is not None and isinstance(leaf, mi.UnionType):
            return ConfigError(source, key, phrase, got)
        words = [_TYPE_WORDS[t] for t in wrong_type["types"].split(" | ") if t in _TYPE_WORDS]
        return ConfigError(source, key, " or ".join(words), _raw(data, path))
    length = _LENGTH.match(what)
    if length:
        return ConfigError(source, key, f"a list of {length['n']} values", got)
    return ConfigError(source, key, phrase or what.removeprefix("Expected "), got)


def _section_type(name: str) -> type:
    return next(f.type for f in msgspec.structs.fields(Config) if f.name == name)


def _raw(data: Any, path: list[str | int]) -> Any:
    """The value given at ``path`` in the loaded data (``None`` if there is none)."""
    for step in path:
        try:
            data = data[step]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _walk(path: list[str | int]) -> tuple[str | None, mi.Type, int]:
    """Along ``path`` in :class:`Config`: the innermost ``expected`` phrase, the type at the
    end, and how many steps of the path name the value to report (the key, plus the index
    of an item in a list of items; a fixed-size vector such as ``origin`` is reported
    whole)."""
    info: mi.Type = _CONFIG_TYPE
    phrase = None
    given = 0
    steps = list(path)
    while True:
        while isinstance(info, mi.Metadata | mi.UnionType):
            if isinstance(info, mi.Metadata):
                phrase = (info.extra or {}).get("expected", phrase)
                info = info.type
                continue
            wanted = (mi.StructType if isinstance(steps[0], str) else mi.TupleType | mi.VarTupleType
                      ) if steps else mi.Type
            members = [t for t in info.types
                       if not isinstance(t, mi.NoneType) and isinstance(_bare(t), wanted)]
            if len(members) != 1:
                break
            info = members[0]
        if not steps:
            return phrase, info, given
        step = steps.pop(0)
        depth = len(path) - len(steps)  # steps taken, this one included
        if depth <= 2 or (isinstance(info, mi.VarTupleType) and given == depth - 1):
            given = depth
        if isinstance(info, mi.StructType) and isinstance(step, str):
            info = next(f.type for f in info.fields if f.name == step)
        elif isinstance(info, mi.TupleType) and isinstance(step, int):
            info = info.item_types[step]
        elif isinstance(info, mi.VarTupleType) and isinstance(step, int):
            info = info.item_type
        else:
            return phrase, info, given


def _bare(info: mi.Type) -> mi.Type:
    while isinstance(info, mi.Metadata):
        info = info.type
    return info


def _numbers(raw: Any, info: mi.Type) -> Any:
    """``raw`` with every number where ``info`` takes a float made a float: an integer
    (``1`` -> ``1.0``), and the strings ``"inf"``, ``"+inf"``, ``"infinity"`` (TOML's own
    ``inf`` needs no help)."""
    info = _bare(info)
    if isinstance(info, mi.UnionType):
        for member in info.types:
            converted = _numbers(raw, member)
            if converted is not raw:
                return converted
        return raw
    if isinstance(info, mi.FloatType):
        if isinstance(raw, str) and raw.strip().lower() in INFINITY:
            return math.inf
        if isinstance(raw, int) and not isinstance(raw, bool):
            return float(raw)
        return raw
    if isinstance(info, mi.StructType) and isinstance(raw, dict):
        fields = {f.name: f.type for f in info.fields}
        return {k: _numbers(v, fields[k]) if k in fields else v for k, v in raw.items()}
    if isinstance(info, mi.TupleType) and isinstance(raw, list) \
            and len(raw) == len(info.item_types):
        return [_numbers(v, t) for v, t in zip(raw, info.item_types, strict=True)]
    if isinstance(info, mi.VarTupleType) and isinstance(raw, list):
        return [_numbers(v, info.item_type) for v in raw]
    return raw


# ---------------------------------------------------------------------- cross-field rules
def check_rules(config: Config) -> None:
    """The rules that need more than one key, or more than a constraint on one value.

    Raises
    ------
    ConfigError
        The first rule broken, naming ``config.source`` and the key.
    """
    broken = next(_broken_rules(config), None)
    if broken is not None:
        raise ConfigError(config.source, *broken)


def _broken_rules(cfg: Config) -> Iterator[tuple[str, str, Any]]:
    lo, hi = cfg.scenario.square
    if not lo < hi:
        yield "scenario.square", "[lo, hi] with lo < hi", list(cfg.scenario.square)
    yield from _altitude_rules(cfg)
    yield from _flock_rules(cfg.flock, cfg.swarm.dim)
    sim = cfg.sim
    if not 10.0 <= sim.sample_rate <= 1.0 / sim.dt:
        yield ("sim.sample_rate", f"a rate between 10 Hz and 1/dt = {1.0 / sim.dt:g} Hz",
               sim.sample_rate)
    yield from _zenoh_rules(cfg.zenoh)
    yield from _share_rules(cfg.share, cfg.flock)
    yield from _sitl_rules(cfg.sitl, cfg.swarm.n)
    yield from _safety_rules(cfg.safety, cfg.flock)
    if cfg.olfati_saber.a > cfg.olfati_saber.b:
        yield ("olfati_saber.a", f"0 < a <= b (b = {cfg.olfati_saber.b})", cfg.olfati_saber.a)
    if not 1.0 <= cfg.spaced.shell_full < cfg.spaced.shell <= 1.7:
        yield ("spaced.shell", "1 <= shell_full < shell <= 1.7 (x d)",
               [cfg.spaced.shell_full, cfg.spaced.shell])
    if cfg.spaced.member_radius < cfg.spaced.shell:
        yield ("spaced.member_radius", f"at least spaced.shell ({cfg.spaced.shell:g} x d)",
               cfg.spaced.member_radius)
    if cfg.flock.strategy not in strategy_names():
        yield ("flock.strategy", "one of " + ", ".join(strategy_names()), cfg.flock.strategy)
    if cfg.mavlink.signing_key:
        try:
            mavsign.read_key(cfg.mavlink.signing_key)
        except mavsign.KeyFileError as exc:
            yield ("mavlink.signing_key", f"a key file of 64 hex characters ({exc})",
                   cfg.mavlink.signing_key)


def _altitude_rules(cfg: Config) -> Iterator[tuple[str, str, Any]]:
    swarm = cfg.swarm
    lo, hi = swarm.min_altitude, swarm.max_altitude
    if not lo < hi:
        yield ("swarm.min_altitude", f"min_altitude < max_altitude (max_altitude = {hi:g} m)",
               lo)
        return
    if cfg.scenario.altitudes is not None:
        a0, a1 = cfg.scenario.altitudes
        if not lo <= a0 < a1 <= hi:
            yield ("scenario.altitudes", f"[lo, hi] with {lo:g} <= lo < hi <= {hi:g} m "
                   "(swarm.min_altitude, swarm.max_altitude)", list(cfg.scenario.altitudes))
    if swarm.dim != 3:
        if cfg.agent.altitude:
            yield ("agent.altitude", "0 in a planar flock (swarm.dim = 2 flies at "
                   "swarm.altitude)", cfg.agent.altitude)
        return
    if not lo <= swarm.altitude <= hi:
        yield ("swarm.altitude", f"an altitude between swarm.min_altitude = {lo:g} m and "
               f"swarm.max_altitude = {hi:g} m", swarm.altitude)
    if cfg.agent.altitude and not lo <= cfg.agent.altitude <= hi:
        yield ("agent.altitude", f"0 (swarm.altitude) or an altitude between "
               f"swarm.min_altitude = {lo:g} m and swarm.max_altitude = {hi:g} m",
               cfg.agent.altitude)
    if cfg.flock.destination is not None and len(cfg.flock.destination) == 3 \
            and not lo <= cfg.flock.destination[2] <= hi:
        yield ("flock.destination", f"a destination altitude between {lo:g} m and {hi:g} m "
               "(swarm.min_altitude, swarm.max_altitude)", list(cfg.flock.destination))


def _flock_rules(flock: FlockConfig, dim: int) -> Iterator[tuple[str, str, Any]]:
    if not flock.d < flock.c:
        yield "flock.d", f"d < c (c = {flock.c})", flock.d
    if not flock.c < flock.b:
        yield "flock.c", f"c < b (b = {flock.b})", flock.c
    for key, spec, size in (("Q", flock.Q, 2 * dim), ("R", flock.R, dim),
                            ("Q_g", flock.Q_g, 2 * dim)):
        if spec is not None:
            problem = _weight_problem(spec, size)
            if problem is not None:
                yield f"flock.{key}", problem, _as_list(spec)
    for key, vec in (("destination", flock.destination),
                     ("destination_velocity", flock.destination_velocity)):
        if vec is not None and len(vec) != dim:
            yield f"flock.{key}", f"{dim} numbers (swarm.dim)", list(vec)
    if flock.destination_velocity is not None and flock.destination is None:
        yield ("flock.destination_velocity", "flock.destination to be set as well",
               list(flock.destination_velocity))


def _weight_problem(spec: Weight, size: int) -> str | None:
    """Why a weight is not symmetric positive definite of ``size`` (paper, eq. 4), or None."""
    if isinstance(spec, tuple):
        rows = [isinstance(item, tuple) for item in spec]
        if not spec or (any(rows) and not all(rows)):
            return "a number, a diagonal list or a square matrix"
        if all(rows) and (len({len(r) for r in spec}) != 1 or len(spec) != len(spec[0])):
            return "a square matrix"
    arr = np.array(spec, dtype=float)
    if arr.size != 1 and arr.shape not in ((size,), (size, size)):
        return f"a number, {size} diagonal values or a {size}x{size} matrix"
    full = weight_matrix(spec, size)
    if not np.all(np.isfinite(full)):
        return "finite values"
    if not np.allclose(full, full.T):
        return "a symmetric matrix"
    if not np.all(np.linalg.eigvalsh(full) > 0.0):
        return "a positive definite matrix"
    return None


def _as_list(spec: Weight) -> Any:
    return [list(r) if isinstance(r, tuple) else r for r in spec] if isinstance(spec, tuple) \
        else spec


def _zenoh_rules(zenoh: ZenohConfig) -> Iterator[tuple[str, str, Any]]:
    for key, endpoints in (("connect", zenoh.connect), ("listen", zenoh.listen)):
        for endpoint in endpoints:
            problem = check_endpoint(endpoint)
            if problem is not None:
                yield f"zenoh.{key}", problem, endpoint
    if zenoh.config and not Path(zenoh.config).is_file():
        yield "zenoh.config", "an existing Zenoh json5 file", zenoh.config


def _share_rules(share: ShareConfig, flock: FlockConfig) -> Iterator[tuple[str, str, Any]]:
    if share.cell_side and share.cell_side < flock.b:
        yield ("share.cell_side", f"a side >= flock.b = {flock.b:g} m, or 0 for flock.b",
               share.cell_side)
        return
    side = share.cell_side or flock.b
    if share.hysteresis > side / 2:
        yield ("share.hysteresis", f"a margin <= half the cell side ({side / 2:g} m)",
               share.hysteresis)


def _sitl_rules(sitl: SitlConfig, n: int) -> Iterator[tuple[str, str, Any]]:
    if sitl.join and (problem := check_endpoint(sitl.join)) is not None:
        yield "sitl.join", problem, sitl.join
    if sitl.sysid_base + n - 1 > 255:
        yield ("sitl.sysid_base", f"a first sysid that leaves room for {n} vehicles "
               "(swarm.n) up to 255", sitl.sysid_base)


def _safety_rules(safety: SafetyConfig, flock: FlockConfig) -> Iterator[tuple[str, str, Any]]:
    if not 0.0 <= safety.distance < flock.d:
        yield "safety.distance", f"0 <= Ds < d (d = {flock.d})", safety.distance
    if safety.enabled and safety.max_accel == 0.0 and math.isinf(flock.max_accel):
        yield ("safety.max_accel", "a finite bound when flock.max_accel is inf",
               safety.max_accel)
    if safety.geofence_box is not None:
        e0, e1, n0, n1 = safety.geofence_box
        if not (e0 < e1 and n0 < n1):
            yield ("safety.geofence_box", "[east_min < east_max, north_min < north_max]",
                   list(safety.geofence_box))
    if not safety.safety_distance(flock) + safety.margin < flock.d:
        yield "safety.margin", "0 <= margin < d - Ds", safety.margin
    if safety.solver != "clarabel":
        import qpsolvers  # heavy: only when a solver other than the default is named

        if safety.solver not in qpsolvers.available_solvers:
            yield ("safety.solver",
                   "one of " + ", ".join(["clarabel", *qpsolvers.available_solvers]),
                   safety.solver)
