"""``swarm-bridge bench fleet``: what one ``vehicle-sim`` process costs and sustains.

Two measurements, each against ``vehicle-sim`` run as a subprocess (its CPU time read
from ``/proc/PID/stat``, so the clients in this process are not counted):

- **fleet**: ``--count`` vehicles (default 100) in one process, each with one client
  here that behaves like a ground station at default stream rates: it sends a GCS
  HEARTBEAT at 1 Hz (keeping its peer slot alive) and reads everything. For ArduPilot,
  whose SR0_* rates are 0, the client asks for all streams at 4 Hz with
  REQUEST_DATA_STREAM, as MAVProxy does by default; PX4 streams its default set
  unasked. Reported over a ``--duration`` window after ``--warmup``: the vehicle
  process's CPU as % of one core, delivered messages/s against the rate the streams
  promise, and whether the fixed-step physics kept up (skipped steps).
- **rate**: one vehicle, blasted by one client with ``--message`` requests at each
  of ``--rates`` msgs/s for ``--step`` seconds. ``param`` (PARAM_REQUEST_READ by index)
  and ``timesync`` (TIMESYNC) are each answered with one reply, counted here;
  ``setpoint`` (SET_POSITION_TARGET_LOCAL_NED, velocity) has no reply and is counted by
  the vehicle (``--stats``). A rate is sustained when under 1 % is lost; the sweep stops
  after the first rate that is not.
- **cost**: ``--count`` vehicles in this process on a simulated clock, flown as a swarm
  agent flies them (its streams and setpoints), unsigned and signed: vehicle-sim CPU
  seconds per vehicle per simulated second, a figure other processes' load does not
  change (:mod:`swarm_bridge.bench.vehicle_cost`).
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from rich.console import Console
from rich.table import Table

from swarm_bridge.bench.vehicle_cost import bench_cost
from swarm_bridge.sitl.processes import Child, ChildFailedError, cpu_seconds
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS
from vehicle_sim.testing import free_udp_ports
from vehicle_sim.vehicle import AP_STREAM_GROUPS, PX4_DEFAULT_RATES

GCS_SYSID, GCS_COMPID = 255, 190
AP_REQUEST_HZ = 4  # MAVProxy's default --streamrate
READY_TIMEOUT = 60.0
"""s for vehicle-sim to print its ready line."""


def register(kinds: argparse._SubParsersAction) -> None:
    """Add ``fleet`` to the ``swarm-bridge bench`` kinds."""
    parser = kinds.add_parser("fleet", help="vehicle-sim CPU at N vehicles, one vehicle's "
                              "sustained message rate", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--count", type=int, default=100, help="vehicles in the fleet run")
    parser.add_argument("--flavour", nargs="+", choices=("ardupilot", "px4"),
                        default=["px4", "ardupilot"], help="one fleet run per flavour")
    parser.add_argument("--duration", type=float, default=30.0,
                        help="measuring window of a fleet run, s")
    parser.add_argument("--warmup", type=float, default=3.0,
                        help="s between the clients' first heartbeat and the window")
    parser.add_argument("--message", nargs="+", choices=("param", "timesync", "setpoint"),
                        default=["param", "setpoint"], help="inbound message(s) of the rate test")
    parser.add_argument("--rates", type=float, nargs="+",
                        default=[500, 1000, 2000, 4000, 8000, 16000, 24000, 32000, 48000,
                                 64000],
                        help="offered msgs/s, in increasing order")
    parser.add_argument("--step", type=float, default=3.0, help="s per offered rate")
    parser.add_argument("--cost-seconds", type=float, default=10.0,
                        help="simulated seconds timed by the cost measurement")
    parser.add_argument("--skip", nargs="*", choices=("fleet", "rate", "cost"), default=[],
                        help="leave a measurement out")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    parser.set_defaults(func=run)


# ------------------------------------------------------------------ vehicle-sim process
def vehicle_sim_argv(count: int, base: int, flavour: str, stats: Path) -> list[str]:
    """The ``vehicle-sim`` command line of one measurement."""
    return [sys.executable, "-m", "vehicle_sim", "--count", str(count), "--base-port",
            str(base), "--flavour", flavour, "--stats", str(stats)]


class SimProcess:
    """``vehicle-sim`` as a subprocess; CPU seconds from /proc, summary from --stats.

    Its stdout and stderr are drained by a thread into ``<stats>.log`` (a
    :class:`~swarm_bridge.sitl.processes.Child`), so a chatty process never blocks on a
    full pipe, and a failure says what it printed.
    """

    def __init__(self, count: int, flavour: str, stats: Path) -> None:
        self.base = free_udp_ports(count)
        self.stats_path = stats
        self.child = Child(f"vehicle-sim ({flavour})",
                           vehicle_sim_argv(count, self.base, flavour, stats),
                           stats.with_suffix(".log"))
        try:
            self.child.wait_for_line("vehicle-sim ready", READY_TIMEOUT)
        except ChildFailedError as exc:
            self.close()
            raise RuntimeError(f"vehicle-sim did not start: {exc}") from None

    def cpu_seconds(self) -> float:
        """User + system CPU time of the process so far, s."""
        used = cpu_seconds(self.child.pid)
        if used is None:
            raise RuntimeError(f"vehicle-sim (pid {self.child.pid}) is gone")
        return used

    def close(self) -> dict[str, Any]:
        """SIGTERM, wait (SIGKILL after 15 s), and return the summary vehicle-sim wrote
        (empty if none)."""
        self.child.stop(grace=15.0)
        try:
            return dict(json.loads(self.stats_path.read_text()))
        except (OSError, ValueError):
            return {}


def _encoder() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)


def _gcs_heartbeat(enc: mavlink.MAVLink) -> bytes:
    """A packed ground-station HEARTBEAT (keeps the client's peer slot alive)."""
    return enc.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0).pack(enc)


def expected_rate(flavour: str) -> float:
    """Messages/s one vehicle streams to a default client (see the module docstring)."""
    if flavour == "px4":
        return sum(PX4_DEFAULT_RATES.values())
    streamed = {mid for _, mids in AP_STREAM_GROUPS.values() for mid in mids}
    return 1.0 + AP_REQUEST_HZ * len(streamed)


# ------------------------------------------------------------------ fleet measurement
def bench_fleet(count: int, flavour: str, duration: float, warmup: float,
                tmp: Path) -> dict[str, Any]:
    """One fleet run; returns the measured numbers (units in the key names)."""
    enc = _encoder()
    sim = SimProcess(count, flavour, tmp / f"fleet_{flavour}.json")
    sel = selectors.DefaultSelector()
    socks: list[socket.socket] = []
    try:
        for k in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.connect(("127.0.0.1", sim.base + k))
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
            socks.append(s)
        heartbeat = _gcs_heartbeat(enc)
        streams = [enc.request_data_stream_encode(1 + k, 1, mavlink.MAV_DATA_STREAM_ALL,
                                                  AP_REQUEST_HZ, 1).pack(enc)
                   for k in range(count)]
        received = 0
        bad = 0
        t_start = time.monotonic()
        next_hb = [t_start + k / count for k in range(count)]  # spread over the second
        for s in socks:
            s.send(heartbeat)
        if flavour == "ardupilot":
            for k, s in enumerate(socks):
                s.send(streams[k])
        window_start = t_start + warmup
        window_end = window_start + duration
        in_window = False
        cpu0 = count0 = 0.0
        t0 = window_start
        while True:
            now = time.monotonic()
            if not in_window and now >= window_start:
                in_window, cpu0, count0 = True, sim.cpu_seconds(), received
                t0 = now
            if now >= window_end:
                break
            for k, due in enumerate(next_hb):
                if due <= now:
                    socks[k].send(heartbeat)
                    next_hb[k] = due + 1.0
            for key, _ in sel.select(timeout=0.01):
                s = key.fileobj
                while True:
                    try:
                        data = s.recv(2048)  # type: ignore[union-attr]
                    except BlockingIOError:
                        break
                    received += 1  # one MAVLink message per datagram
                    bad += data[:1] != b"\xfd"
        t1 = time.monotonic()
        cpu1 = sim.cpu_seconds()
        delivered = received - count0
    finally:
        for s in socks:
            sel.unregister(s)
            s.close()
        sel.close()
        summary = sim.close()
    window = t1 - t0
    per_s = delivered / window
    expected = expected_rate(flavour) * count
    return {
        "flavour": flavour, "vehicles": count, "window_s": round(window, 2),
        "cpu_percent_of_core": round((cpu1 - cpu0) / window * 100.0, 1),
        "delivered_msgs_per_s": round(per_s, 1), "expected_msgs_per_s": round(expected, 1),
        "delivered_fraction": round(per_s / expected, 4), "not_mavlink2": bad,
        "physics_steps": summary.get("steps"), "skipped_steps": summary.get("skipped_steps"),
        "sim_rx_dropped": summary.get("rx_dropped"),
    }


# ------------------------------------------------------------------ rate measurement
def _requests(kind: str, n_params: int) -> tuple[list[bytes], bool]:
    """A cycle of packed requests of ``kind`` and whether each one is answered."""
    enc = _encoder()
    if kind == "param":
        return [enc.param_request_read_encode(1, 1, b"", i).pack(enc)
                for i in range(n_params)], True
    if kind == "timesync":
        return [enc.timesync_encode(0, 1000 + i).pack(enc) for i in range(256)], True
    return [enc.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0xDC7, 0, 0, 0, 0.1 * (i % 10), 0, 0, 0, 0, 0,
        0, 0).pack(enc) for i in range(100)], False


def _reply_type(kind: str) -> bytes:
    """The MAVLink 2 message id (3 bytes, little-endian) of the reply to ``kind``."""
    mid = mavlink.MAVLINK_MSG_ID_PARAM_VALUE if kind == "param" else \
        mavlink.MAVLINK_MSG_ID_TIMESYNC
    return mid.to_bytes(3, "little")


def bench_rate(kind: str, rates: list[float], step: float, flavour: str,
               tmp: Path) -> dict[str, Any]:
    """Offer ``kind`` at each rate to a fresh single vehicle; loss per rate."""
    table = PX4_PARAMS if flavour == "px4" else ARDUPILOT_PARAMS
    frames, answered = _requests(kind, len(table))
    reply_id = _reply_type(kind) if answered else b""
    rows = []
    for rate in rates:
        sim = SimProcess(1, flavour, tmp / f"rate_{kind}_{int(rate)}.json")
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
            s.connect(("127.0.0.1", sim.base))
            s.setblocking(False)
            s.send(_gcs_heartbeat(_encoder()))
            time.sleep(0.3)
            replies = 0
            sent = 0
            cpu0 = sim.cpu_seconds()
            t0 = time.monotonic()
            end = t0 + step
            while (now := time.monotonic()) < end:
                due = int((now - t0) * rate)
                while sent < due:
                    s.send(frames[sent % len(frames)])
                    sent += 1
                while True:
                    try:
                        data = s.recv(2048)
                    except BlockingIOError:
                        break
                    replies += data[7:10] == reply_id
                time.sleep(0.0005)
            cpu1 = sim.cpu_seconds()
            drain_end = time.monotonic() + 1.0  # late replies still count
            while time.monotonic() < drain_end:
                try:
                    data = s.recv(2048)
                except BlockingIOError:
                    time.sleep(0.005)
                    continue
                replies += data[7:10] == reply_id
        finally:
            s.close()
            summary = sim.close()
        handled = replies if answered else sum(
            int(summary.get(k, 0)) for k in ("setpoints_accepted", "setpoints_ignored",
                                             "setpoints_rejected"))
        loss = 1.0 - handled / max(sent, 1)
        rows.append({"offered_per_s": rate, "sent": sent, "sent_per_s": round(sent / step, 1),
                     "handled": handled, "loss": round(loss, 4),
                     "cpu_percent_of_core": round((cpu1 - cpu0) / step * 100.0, 1)})
        if loss >= 0.01:
            break
    ok = [r for r in rows if r["loss"] < 0.01]
    return {"message": kind, "flavour": flavour, "step_s": step, "rows": rows,
            "sustained_per_s": max((r["sent_per_s"] for r in ok), default=0.0)}


# ------------------------------------------------------------------ output
def _fleet_table(results: list[dict[str, Any]]) -> Table:
    t = Table(title="vehicle-sim fleet: one process, one client per vehicle")
    t.add_column("flavour", no_wrap=True)
    for col in ("vehicles", "CPU % of a core", "delivered msg/s", "expected msg/s",
                "delivered", "skipped steps"):
        t.add_column(col, justify="right")
    for r in results:
        t.add_row(r["flavour"], str(r["vehicles"]), f"{r['cpu_percent_of_core']:.1f}",
                  f"{r['delivered_msgs_per_s']:.0f}", f"{r['expected_msgs_per_s']:.0f}",
                  f"{r['delivered_fraction']:.1%}", str(r["skipped_steps"]))
    return t


def _rate_table(result: dict[str, Any]) -> Table:
    t = Table(title=f"one {result['flavour']} vehicle, {result['message']} requests: "
                    f"sustained {result['sustained_per_s']:.0f} msg/s (< 1 % lost)")
    for col in ("offered msg/s", "sent msg/s", "handled", "lost", "CPU % of a core"):
        t.add_column(col, justify="right")
    for r in result["rows"]:
        t.add_row(f"{r['offered_per_s']:.0f}", f"{r['sent_per_s']:.0f}", str(r["handled"]),
                  f"{r['loss']:.2%}", f"{r['cpu_percent_of_core']:.1f}")
    return t


def _cost_table(results: list[dict[str, Any]]) -> Table:
    t = Table(title="vehicle-sim cost: agent streams and setpoints, simulated clock")
    t.add_column("flavour", no_wrap=True)
    for col in ("vehicles", "signed", "CPU ms per vehicle-s", "% of a core per vehicle",
                "sent msg/s per vehicle", "received msg/s per vehicle",
                "steps in the steady arrays"):
        t.add_column(col, justify="right")
    for r in results:
        t.add_row(r["flavour"], str(r["vehicles"]), "yes" if r["signed"] else "no",
                  f"{r['cpu_ms_per_vehicle_s']:.2f}", f"{r['cpu_ms_per_vehicle_s'] / 10:.2f}",
                  f"{r['tx_msgs_per_vehicle_s']:.0f}", f"{r['rx_msgs_per_vehicle_s']:.0f}",
                  f"{r['in_arrays']:.0%}")
    return t


def run(args: argparse.Namespace) -> int:
    console = Console()
    out: dict[str, Any] = {"load_before": os.getloadavg(), "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmpdir:
        tmp = Path(tmpdir)
        if "fleet" not in args.skip:
            fleet = []
            for flavour in args.flavour:
                with console.status(f"{args.count} {flavour} vehicles, "
                                    f"{args.warmup + args.duration:.0f} s ..."):
                    fleet.append(bench_fleet(args.count, flavour, args.duration, args.warmup,
                                             tmp))
            out["fleet"] = fleet
            console.print(_fleet_table(fleet))
        if "rate" not in args.skip:
            rate = []
            for kind in args.message:
                with console.status(f"blasting one vehicle with {kind} ..."):
                    rate.append(bench_rate(kind, args.rates, args.step, args.flavour[0], tmp))
                console.print(_rate_table(rate[-1]))
            out["rate"] = rate
        if "cost" not in args.skip:
            cost = []
            for flavour in args.flavour:
                for signed in (False, True):
                    with console.status(f"cost of {args.count} {flavour} vehicles ..."):
                        cost.append(bench_cost(args.count, flavour, args.cost_seconds, signed))
            out["cost"] = cost
            console.print(_cost_table(cost))
    out["load_after"] = os.getloadavg()
    console.print(f"load average before {out['load_before'][0]:.2f}, after "
                  f"{out['load_after'][0]:.2f} ({out['cpus']} CPUs)")
    if args.out is not None:
        args.out.write_text(json.dumps(out, indent=2) + "\n")
    return 0
