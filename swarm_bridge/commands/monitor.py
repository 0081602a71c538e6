"""``swarm-bridge monitor``: a live member table of a swarm, or JSON lines (DESIGN section 6).

Table columns: sysid, flavour, mode, armed, x, y, z (ENU m, swarm frame), speed (m/s),
age (s since the measurement), flags. With ``--json``: one JSON object per line per member
and update (a member whose latest state changed since the previous poll, polled at
``--rate``), with ``t`` (s, UNIX epoch of the line), ``sysid``, ``seq``, ``flavour``,
``mode``, ``armed``, ``flags``, ``x``, ``y``, ``z`` (m, ENU), ``vx``, ``vy``, ``vz`` (m/s,
ENU), ``speed`` (m/s) and ``age`` (s). Stops on SIGINT/SIGTERM, after ``--duration`` s or
after ``--count`` lines (JSON) or refreshes (table).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import IO, Any

from swarm_bridge.commands.common import StopSignal, add_swarm_options, swarm_overrides
from swarm_bridge.config import load_config
from swarm_bridge.share.bus import Received, SwarmBus
from swarm_bridge.share.codec import StatusFlags
from swarm_bridge.share.session import ZenohOpenError, open_session


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("monitor", help="live member table of a swarm (or --json lines)",
                            description=__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    add_swarm_options(parser)
    parser.add_argument("--json", action="store_true",
                        help="one JSON object per line per member and update")
    parser.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                        help="poll / refresh rate (default 10 Hz)")
    parser.add_argument("--duration", type=float, default=None, metavar="T",
                        help="stop after T seconds")
    parser.add_argument("--count", type=int, default=None, metavar="K",
                        help="stop after K JSON lines (or K table refreshes)")
    parser.set_defaults(func=run)


def flag_names(flags: StatusFlags) -> list[str]:
    """Names of the set flags, lower case (``["armed", "airborne"]``)."""
    return [f.name.lower() for f in StatusFlags if f.name and flags & f]


def member_row(sysid: int, received: Received, now: float) -> dict[str, Any]:
    """The JSON object of one member's latest state at ``now`` (s, UNIX epoch)."""
    rec = received.record
    x, y, z = rec.position
    vx, vy, vz = rec.velocity
    return {
        "t": round(now, 3), "sysid": sysid, "seq": rec.seq, "flavour": rec.flavour.name.lower(),
        "mode": rec.mode, "armed": bool(rec.flags & StatusFlags.ARMED),
        "flags": flag_names(rec.flags), "x": x, "y": y, "z": z, "vx": vx, "vy": vy, "vz": vz,
        "speed": math.sqrt(vx * vx + vy * vy + vz * vz), "age": round(now - rec.time, 4),
    }


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.rate) and 0.1 <= args.rate <= 1000.0):
        print("swarm-bridge monitor: --rate must be between 0.1 and 1000 Hz", file=sys.stderr)
        return 2
    if args.count is not None and args.count < 1:
        print("swarm-bridge monitor: --count must be >= 1", file=sys.stderr)
        return 2
    config = load_config(args.config, swarm_overrides(args))
    try:
        session = open_session(config.zenoh)
    except ZenohOpenError as exc:
        print(f"swarm-bridge monitor: {exc}", file=sys.stderr)
        return 1
    with session, SwarmBus(session, config.swarm.id, config.zenoh.prefix) as bus, \
            StopSignal() as stop:
        deadline = None if args.duration is None else time.monotonic() + args.duration
        try:
            if args.json:
                _json_loop(bus, stop, args, deadline, sys.stdout)
            else:
                _table_loop(bus, stop, args, deadline, config.swarm.id)
        except BrokenPipeError:
            # The reader left (``| head``): point stdout at /dev/null so the interpreter's
            # final flush does not fail again (Python docs, "Note on SIGPIPE").
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _json_loop(bus: SwarmBus, stop: StopSignal, args: argparse.Namespace,
               deadline: float | None, out: IO[str]) -> None:
    shown: dict[int, tuple[int, float]] = {}
    lines = 0
    period = 1.0 / args.rate
    while not stop.stopped:
        latest = bus.latest()
        now = time.time()
        for sysid in list(shown):
            if sysid not in latest:
                del shown[sysid]
        for sysid in sorted(latest):
            rec = latest[sysid].record
            if shown.get(sysid) == (rec.seq, rec.time):
                continue
            shown[sysid] = (rec.seq, rec.time)
            out.write(json.dumps(member_row(sysid, latest[sysid], now)) + "\n")
            lines += 1
            if args.count is not None and lines >= args.count:
                out.flush()
                return
        out.flush()
        if _finished(deadline) or stop.wait(_sleep(period, deadline)):
            return


def _finished(deadline: float | None) -> bool:
    return deadline is not None and time.monotonic() >= deadline


def _sleep(period: float, deadline: float | None) -> float:
    if deadline is None:
        return period
    return max(0.0, min(period, deadline - time.monotonic()))


def _table_loop(bus: SwarmBus, stop: StopSignal, args: argparse.Namespace,
                deadline: float | None, swarm: str) -> None:
    from rich.console import Console
    from rich.live import Live

    console = Console()
    refreshes = 0
    period = 1.0 / args.rate
    with Live(_table(bus, swarm), console=console, auto_refresh=False, transient=False) as live:
        while not stop.stopped:
            live.update(_table(bus, swarm), refresh=True)
            refreshes += 1
            if args.count is not None and refreshes >= args.count:
                return
            if _finished(deadline) or stop.wait(_sleep(period, deadline)):
                return


def _table(bus: SwarmBus, swarm: str) -> Any:
    from rich.table import Table

    latest = bus.latest()
    stats = bus.stats
    now = time.time()
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(stats.rejected.items())) or "none"
    table = Table(
        title=f"swarm {swarm}: {len(latest)} members with state, {len(bus.members())} alive",
        caption=f"{stats.accepted} states accepted, rejected: {rejected}; "
                f"{stats.joins} joins, {stats.leaves} leaves (ENU m, m/s, s)",
    )
    for name in ("sysid", "flavour", "mode", "armed", "x", "y", "z", "speed", "age", "flags"):
        table.add_column(name, justify="right" if name not in ("flavour", "mode", "flags")
                         else "left")
    for sysid in sorted(latest):
        row = member_row(sysid, latest[sysid], now)
        table.add_row(
            str(sysid), row["flavour"], row["mode"], "yes" if row["armed"] else "no",
            f"{row['x']:.1f}", f"{row['y']:.1f}", f"{row['z']:.1f}", f"{row['speed']:.1f}",
            f"{row['age']:.2f}", " ".join(f for f in row["flags"] if f != "armed"),
        )
    return table
