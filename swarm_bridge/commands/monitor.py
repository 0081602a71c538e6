"""``swarm-bridge monitor``: a live member table of a swarm, or JSON lines (DESIGN section 6).

Table columns: sysid, flavour, mode, armed, x, y, z (ENU m, swarm frame), speed (m/s),
age (s since the measurement), flags. With ``--json``: one JSON object per line per member
and update (a member whose latest state changed since the previous poll, polled at
``--rate``), with ``t`` (s, UNIX epoch of the line), ``sysid``, ``seq``, ``flavour``,
``mode``, ``armed``, ``flags``, ``x``, ``y``, ``z`` (m, ENU), ``vx``, ``vy``, ``vz`` (m/s,
ENU), ``speed`` (m/s), ``age`` (s) and ``centroid``: the member's agreed flock-centroid
estimate while the flock navigates (``{"x", "y", "z"}``, ENU m: the state's position plus
the offset of the record attached to it, and ``degree``, its sight-weight sum D), or
``null`` when its state carries no valid record. The table shows the estimate's east and
north in an ``agreed`` column while some member sends one. Stops on SIGINT/SIGTERM, after
``--duration`` s or after ``--count`` lines (JSON) or refreshes (table).

``--rerun``, ``--rerun-connect ADDR`` and ``--rerun-save FILE.rrd`` also stream every
poll to Rerun (:mod:`swarm_bridge.rerun_live`): the members with a state, advanced to
the poll time by their velocity as a neighbour table does (at most 0.5 s), their
velocities, the links closer than ``flock.c``, the members' agreed centroid estimates, the
config's obstacles and the flock metrics, on the timeline ``time`` (s since the first poll).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import IO, Any

import numpy as np

from swarm_bridge.commands.common import StopSignal, add_swarm_options, swarm_overrides
from swarm_bridge.config import Config, load_config
from swarm_bridge.rerun_live import RerunError, add_rerun_options, open_flock_log, rerun_target
from swarm_bridge.rerun_log import FlockLog
from swarm_bridge.share.bus import Received, SwarmBus
from swarm_bridge.share.codec import CentroidRecord, StateRecord, StatusFlags
from swarm_bridge.share.session import ZenohOpenError, open_session
from swarm_bridge.sitl.recorder import snapshot_states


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
    add_rerun_options(parser)
    parser.set_defaults(func=run)


def flag_names(flags: StatusFlags) -> list[str]:
    """Names of the set flags, lower case (``["armed", "airborne"]``)."""
    return [f.name.lower() for f in StatusFlags if f.name and flags & f]


def agreed_centroid(record: StateRecord, centroid: CentroidRecord) -> tuple[float, float, float]:
    """A member's agreed flock-centroid estimate, ENU m: its state's position plus the
    offset of the centroid record attached to that state."""
    position, offset = record.position, centroid.offset
    return (position[0] + offset[0], position[1] + offset[1], position[2] + offset[2])


def member_row(sysid: int, received: Received, now: float) -> dict[str, Any]:
    """The JSON object of one member's latest state at ``now`` (s, UNIX epoch)."""
    rec = received.record
    x, y, z = rec.position
    vx, vy, vz = rec.velocity
    centroid = received.centroid
    return {
        "t": round(now, 3), "sysid": sysid, "seq": rec.seq, "flavour": rec.flavour.name.lower(),
        "mode": rec.mode, "armed": bool(rec.flags & StatusFlags.ARMED),
        "flags": flag_names(rec.flags), "x": x, "y": y, "z": z, "vx": vx, "vy": vy, "vz": vz,
        "speed": math.sqrt(vx * vx + vy * vy + vz * vz), "age": round(now - rec.time, 4),
        "centroid": None if centroid is None else {
            **dict(zip("xyz", agreed_centroid(rec, centroid), strict=True)),
            "degree": centroid.degree},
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
        feed = _rerun_feed(args, config)
        session = open_session(config.zenoh)
    except (RerunError, ZenohOpenError) as exc:
        print(f"swarm-bridge monitor: {exc}", file=sys.stderr)
        return 1
    with session, SwarmBus(session, config.swarm.id, config.zenoh.prefix) as bus, \
            StopSignal() as stop:
        deadline = None if args.duration is None else time.monotonic() + args.duration
        try:
            if args.json:
                _json_loop(bus, stop, args, deadline, sys.stdout, feed)
            else:
                _table_loop(bus, stop, args, deadline, config.swarm.id, feed)
        except BrokenPipeError:
            # The reader left (``| head``): point stdout at /dev/null so the interpreter's
            # final flush does not fail again (Python docs, "Note on SIGPIPE").
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        finally:
            if feed is not None:
                feed.close()
    return 0


class RerunMembers:
    """Each poll's members with a state, logged to a :class:`FlockLog` (time from the
    first poll, s)."""

    def __init__(self, log: FlockLog) -> None:
        self.log = log
        self.start: float | None = None

    def poll(self, latest: dict[int, Received], now: float) -> None:
        """Log the members of ``latest`` at ``now`` (s, UNIX), if there are any."""
        if not latest:
            return
        if self.start is None:
            self.start = now
        sysids = sorted(latest)
        states, _ = snapshot_states(latest, sysids, now)
        agreed = {sysid: agreed_centroid(got.record, got.centroid)
                  for sysid, got in sorted(latest.items()) if got.centroid is not None}
        self.log.log(now - self.start, np.array(sysids), states[:, :3], states[:, 3:],
                     agreed=agreed)

    def close(self) -> None:
        self.log.close()


def _rerun_feed(args: argparse.Namespace, config: Config) -> RerunMembers | None:
    """The Rerun feed the ``--rerun*`` options ask for, or None; raises RerunError."""
    target = rerun_target(args)
    if not target.wanted:
        return None
    flock = config.flock
    return RerunMembers(open_flock_log(
        target, c=flock.c, obstacles=config.obstacles,
        destination=None if flock.destination is None
        else np.asarray(flock.destination, dtype=float)))


def _json_loop(bus: SwarmBus, stop: StopSignal, args: argparse.Namespace,
               deadline: float | None, out: IO[str], feed: RerunMembers | None) -> None:
    shown: dict[int, tuple[int, float]] = {}
    lines = 0
    period = 1.0 / args.rate
    while not stop.stopped:
        latest = bus.latest()
        now = time.time()
        if feed is not None:
            feed.poll(latest, now)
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
                deadline: float | None, swarm: str, feed: RerunMembers | None) -> None:
    from rich.console import Console
    from rich.live import Live

    console = Console()
    refreshes = 0
    period = 1.0 / args.rate
    with Live(_table(bus, swarm), console=console, auto_refresh=False, transient=False) as live:
        while not stop.stopped:
            if feed is not None:
                feed.poll(bus.latest(), time.time())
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
    centroids_rejected = ", ".join(
        f"{k} {v}" for k, v in sorted(stats.centroids_rejected.items())) or "none"
    table = Table(
        title=f"swarm {swarm}: {len(latest)} members with state, {len(bus.members())} alive",
        caption=f"{stats.accepted} states accepted, rejected: {rejected}; "
                f"{stats.centroids} agreed-centroid records accepted, rejected: "
                f"{centroids_rejected}; "
                f"{stats.joins} joins, {stats.leaves} leaves (ENU m, m/s, s)",
    )
    rows = [member_row(sysid, latest[sysid], now) for sysid in sorted(latest)]
    navigating = any(row["centroid"] is not None for row in rows)
    names = ("sysid", "flavour", "mode", "armed", "x", "y", "z", "speed", "age") \
        + (("agreed",) if navigating else ()) + ("flags",)
    for name in names:
        table.add_column(name, justify="right" if name not in ("flavour", "mode", "flags")
                         else "left")
    for row in rows:
        agreed = row["centroid"]
        cells = [str(row["sysid"]), row["flavour"], row["mode"], "yes" if row["armed"] else "no",
                 f"{row['x']:.1f}", f"{row['y']:.1f}", f"{row['z']:.1f}", f"{row['speed']:.1f}",
                 f"{row['age']:.2f}"]
        if navigating:
            cells.append("-" if agreed is None else f"{agreed['x']:.1f}, {agreed['y']:.1f}")
        table.add_row(*cells, " ".join(f for f in row["flags"] if f != "armed"))
    return table
