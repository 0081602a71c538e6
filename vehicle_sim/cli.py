"""The ``vehicle-sim`` command line (DESIGN section 6).

::

    vehicle-sim --count N --base-port P [--sysid-base 1] [--flavour ardupilot|px4]
                [--bind 127.0.0.1] [--home LAT,LON,ALT] [--out udp:HOST:PORT ...]
                [--positions CSV] [--tlog-dir DIR] [--seed S] [--wind SPEED[,DIR[,GUST]]]
                [--gps-noise M] [--physics-rate HZ] [--param NAME=VALUE ...] [--duration T]
                [--boot-time S] [--signing-key FILE] [--stream NAME=HZ ...] [--stats FILE]
    vehicle-sim --list-params ardupilot|px4

Vehicle k (0-based) listens on UDP BIND:(P + k) with sysid (sysid-base + k). Once every
socket is bound one line ``vehicle-sim ready: N vehicles on BIND:P..P+N-1`` goes to
stdout. SIGINT/SIGTERM close the sockets, flush the tlogs and exit 0. ``--list-params``
prints the parameters of a flavour, one ``NAME DEFAULT UNIT`` line each, and exits: what
``--param`` accepts, for tools that check a NAME before launching vehicles. With
``--signing-key FILE`` every vehicle boots signing (vehicle_sim.vehicle.signing); the
``--stats`` counters include what it rejected unsigned or badly signed. ``--stream
NAME=HZ`` sets the boot-time rate of one message (0 off) on every vehicle, as PX4's
``mavlink stream`` does; a client's SET_MESSAGE_INTERVAL still overrides it. ``--boot-time S``
(the parameter ``SIM_BOOT_TIME``) keeps every vehicle unarmable for S seconds after start,
as the firmware boots (vehicle_sim.vehicle.boot); the default is the firmware's own
(ArduCopter 23 s, PX4 5 s), 0 is ready at once.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import math
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vehicle_sim.fleet import DEFAULT_HOME, Fleet, FleetConfig
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS
from vehicle_sim.vehicle import FLAVOURS, PX4, Home


def _home(text: str) -> Home:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT (deg, deg, m AMSL), got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers LAT,LON,ALT, got {text!r}") \
            from None
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)) \
            or abs(lat) > 90 or abs(lon) > 180:
        raise argparse.ArgumentTypeError(f"LAT must be in [-90, 90] and LON in [-180, 180], "
                                         f"got {text!r}")
    return Home(lat, lon, alt)


def _out(text: str) -> tuple[str, int]:
    if not text.startswith("udp:") or text.count(":") != 2:
        raise argparse.ArgumentTypeError(f"expected udp:HOST:PORT, got {text!r}")
    _, host, port = text.split(":")
    try:
        p = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad port in {text!r}") from None
    if not host or not 1 <= p <= 65535:
        raise argparse.ArgumentTypeError(f"expected udp:HOST:PORT with port 1..65535, got {text!r}")
    return host, p


def _wind(text: str) -> tuple[float, float, float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SPEED[,DIR[,GUST]], got {text!r}") from None
    if not 1 <= len(vals) <= 3 or any(not math.isfinite(v) for v in vals) or vals[0] < 0 \
            or (len(vals) == 3 and vals[2] < 0):
        raise argparse.ArgumentTypeError(f"expected SPEED[,DIR[,GUST]] with SPEED, GUST >= 0 "
                                         f"(m/s, deg from), got {text!r}")
    speed = vals[0]
    direction = vals[1] if len(vals) > 1 else 0.0
    gust = vals[2] if len(vals) > 2 else 0.2 * speed
    return speed, direction, gust


def name_value(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` (a parameter or a stream rate) as (upper-case name, finite float);
    an ``argparse`` type."""
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name.strip() or not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with a finite number, got {text!r}")
    return name.strip().upper(), number


class _ListParams(argparse.Action):
    """``--list-params FLAVOUR``: print that flavour's parameters and exit (like --version)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        for spec in PX4_PARAMS if values == PX4 else ARDUPILOT_PARAMS:
            print(f"{spec.name} {spec.default:g} {spec.unit}".rstrip())
        parser.exit()


def _positive(kind: type, name: str, minimum: float = 0.0,
              inclusive: bool = False) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not math.isfinite(v) or (v < minimum if inclusive else v <= minimum):
            op = ">=" if inclusive else ">"
            raise argparse.ArgumentTypeError(
                f"{name}: expected a value {op} {minimum}, got {text!r}")
        return v
    return parse


def read_positions(path: Path) -> dict[int, tuple[float, float, float]]:
    """Read a positions CSV: header ``sysid,x,y`` or ``sysid,x,y,z`` (ENU metres)."""
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    if not rows:
        raise ValueError(f"{path}: empty file")
    header = [h.strip() for h in rows[0]]
    if header not in (["sysid", "x", "y"], ["sysid", "x", "y", "z"]):
        raise ValueError(f"{path}: header must be 'sysid,x,y' or 'sysid,x,y,z', got "
                         f"{','.join(header)!r}")
    out: dict[int, tuple[float, float, float]] = {}
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}:{lineno}: expected {len(header)} fields, got {len(row)}")
        try:
            sysid = int(row[0])
            vals = [float(c) for c in row[1:]]
        except ValueError:
            raise ValueError(f"{path}:{lineno}: not a number in {row!r}") from None
        if any(not math.isfinite(v) for v in vals):
            raise ValueError(f"{path}:{lineno}: non-finite coordinate")
        if sysid in out:
            raise ValueError(f"{path}:{lineno}: sysid {sysid} listed twice")
        out[sysid] = (vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0)
    return out


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``vehicle-sim``."""
    p = argparse.ArgumentParser(
        prog="vehicle-sim",
        description="Simulated ArduPilot Copter / PX4 multirotors speaking MAVLink over UDP.")
    p.add_argument("--list-params", action=_ListParams, choices=FLAVOURS, metavar="FLAVOUR",
                   help="print the parameters --param accepts for FLAVOUR "
                        "(NAME DEFAULT UNIT per line) and exit")
    p.add_argument("--count", type=_positive(int, "--count"), required=True,
                   help="number of vehicles")
    p.add_argument("--base-port", type=_positive(int, "--base-port"), required=True,
                   help="UDP port of vehicle 0; vehicle k listens on base-port + k")
    p.add_argument("--sysid-base", type=_positive(int, "--sysid-base"), default=1,
                   help="system id of vehicle 0 (default 1)")
    p.add_argument("--flavour", choices=FLAVOURS, default="ardupilot",
                   help="autopilot to imitate (default ardupilot)")
    p.add_argument("--bind", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--home", type=_home,
                   default=Home(DEFAULT_HOME.lat, DEFAULT_HOME.lon, DEFAULT_HOME.alt),
                   help="swarm origin LAT,LON,ALT (deg, deg, m AMSL); default SITL CMAC; "
                        "a southern latitude needs the = form: --home=-35.36,149.17,584")
    p.add_argument("--out", type=_out, action="append", default=[], metavar="udp:HOST:PORT",
                   help="also stream every vehicle to this endpoint (repeatable)")
    p.add_argument("--positions", type=Path, metavar="CSV",
                   help="homes as ENU offsets from --home: header sysid,x,y[,z] (m)")
    p.add_argument("--spacing", type=_positive(float, "--spacing"), default=5.0,
                   help="grid spacing (m) of vehicles not in --positions (default 5)")
    p.add_argument("--tlog-dir", type=Path, metavar="DIR", help="write one tlog per vehicle")
    p.add_argument("--seed", type=int, default=0, help="seed of wind gusts and GPS noise")
    p.add_argument("--wind", type=_wind, default=(0.0, 0.0, 0.0), metavar="SPEED[,DIR[,GUST]]",
                   help="mean wind m/s, from-direction deg, gust sigma m/s (default none)")
    p.add_argument("--gps-noise", type=_positive(float, "--gps-noise", 0.0, inclusive=True),
                   default=0.0, metavar="M", help="position error 1-sigma, m (default 0)")
    p.add_argument("--physics-rate", type=_positive(float, "--physics-rate"), default=100.0,
                   metavar="HZ", help="fixed physics step rate (default 100 Hz)")
    p.add_argument("--max-peers", type=_positive(int, "--max-peers"), default=8,
                   help="UDP peers answered per vehicle (default 8)")
    p.add_argument("--peer-timeout", type=_positive(float, "--peer-timeout"), default=10.0,
                   metavar="S", help="forget a peer silent this long (default 10 s)")
    p.add_argument("--param", type=name_value, action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter on every vehicle at boot, e.g. SIM_DRAG=0 (repeatable)")
    p.add_argument("--boot-time", type=_positive(float, "--boot-time", 0.0, inclusive=True),
                   metavar="S", help="seconds after start before a vehicle can arm, as the "
                   "firmware boots (default: ardupilot 23, px4 5; 0 = at once); the "
                   "parameter SIM_BOOT_TIME")
    p.add_argument("--duration", type=_positive(float, "--duration"), metavar="T",
                   help="exit after T seconds (default: run until signalled)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (64 hex characters): vehicles boot with "
                        "signing on; {sysid} in FILE gives each vehicle its own key")
    p.add_argument("--stream", type=name_value, action="append", default=[], metavar="NAME=HZ",
                   help="boot-time stream rate of message NAME on every vehicle, e.g. "
                        "RC_CHANNELS=0 (off) or ATTITUDE=4 (repeatable)")
    p.add_argument("--stats", type=Path, metavar="FILE",
                   help="on exit, write scheduler and message counters as JSON to FILE")
    return p


def config_from_args(args: argparse.Namespace) -> FleetConfig:
    """A validated :class:`FleetConfig` from parsed arguments (raises ``ValueError``)."""
    positions = read_positions(args.positions) if args.positions is not None else {}
    params = dict(args.param)
    if args.boot_time is not None:
        if "SIM_BOOT_TIME" in params:
            raise ValueError("give the boot time once: --boot-time or --param SIM_BOOT_TIME")
        params["SIM_BOOT_TIME"] = args.boot_time
    cfg = FleetConfig(count=args.count, base_port=args.base_port, sysid_base=args.sysid_base,
                      flavour=args.flavour, bind=args.bind, home=args.home, outs=args.out,
                      positions=positions, spacing=args.spacing, tlog_dir=args.tlog_dir,
                      seed=args.seed, wind=args.wind, gps_noise=args.gps_noise,
                      physics_rate=args.physics_rate, max_peers=args.max_peers,
                      peer_timeout=args.peer_timeout, params=params,
                      signing_key=args.signing_key, streams=dict(args.stream))
    cfg.validate()
    return cfg


async def _amain(fleet: Fleet, duration: float | None) -> None:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, fleet.request_stop)

    def ready() -> None:
        sys.stdout.write(fleet.ready_line + "\n")
        sys.stdout.flush()

    await fleet.run(on_ready=ready, duration=duration)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vehicle-sim`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
        fleet = Fleet(cfg)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        asyncio.run(_amain(fleet, args.duration))
    except OSError as exc:
        print(f"vehicle-sim: cannot bind {cfg.bind}:{cfg.base_port}..: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    if args.stats is not None:
        try:
            args.stats.write_text(json.dumps(fleet.summary(), indent=2) + "\n")
        except OSError as exc:
            print(f"vehicle-sim: cannot write {args.stats}: {exc.strerror}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
