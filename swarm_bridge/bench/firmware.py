"""``swarm-bridge bench firmware``: the same command sequence on the real firmware and on
vehicle_sim's matching flavour, side by side.

Per autopilot (ArduCopter SITL vs vehicle_sim ``ardupilot``, PX4 SIH vs vehicle_sim
``px4``), one vehicle flies: take-off to ``--altitude`` (ArduCopter: GUID_OPTIONS 48,
GUIDED, arm, NAV_TAKEOFF; PX4: OFFBOARD on the agent's setpoints, arm, climb), hover,
acceleration steps north of 1 and 3 m/s^2 for ``--step`` s each from hover (raw
acceleration-only setpoints, and for PX4 also the agent's setpoint form), the setpoints
stopped, LAND. Reported per backend:

- boot: seconds from the launch to armed (arming tried every second; vehicle_sim boots
  for its default SIM_BOOT_TIME), and each change of the readiness signals until then
  (HEARTBEAT state, GPS fix, position, EKF flags, SYS_STATUS pre-arm bit, STATUSTEXTs);
- take-off: rise time (10 -> 90 % of the climb, s), overshoot (m), steady-state error
  over the last 2 s of the hover (m);
- each step: the north velocity at its end (m/s) against the ideal ``a * step``;
- setpoints stopped: the mode and horizontal speed (m/s) ``--silence`` s later;
- LAND: seconds from the command to disarmed.

Hover and braking use a PD on position through the same setpoint path (ENU m, m/s,
m/s^2). Both backends run at real time; one vehicle each, one after the other.

Each phase's trajectory (position from where the phase began, velocity) is kept, and the
RMS between the firmware's and vehicle_sim's is reported per phase and on average: the
figure vehicle_sim's defaults are tuned against. ``--firmware-from`` reuses the firmware
half of an earlier ``--out``; ``--vehicle-param`` sets vehicle_sim parameters (the old
defaults, say, for the "before" table).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from swarm_bridge.frames import ENU_TO_NED, NED_TO_ENU, SwarmFrame
from swarm_bridge.link import MavlinkLink
from swarm_bridge.link import modes as link_modes
from swarm_bridge.link.setpoint_form import SetpointForm, setpoint_form_for
from swarm_bridge.sitl.firmware import ARDUCOPTER, PX4, Home, missing_reason, running_firmware
from vehicle_sim.cli import name_value

HOME = Home(47.397742, 8.545594, 488.0)
FLAVOUR = {ARDUCOPTER: "ardupilot", PX4: "px4"}
RATE = 20.0  # Hz, setpoints and samples
KP, KD = 1.0, 2.0  # 1/s^2, 1/s: the hover / brake PD
ARM_EVERY = 1.0  # s between arm attempts
ARM_TIMEOUT = 120.0  # s
MAX_HOME_DISTANCE = 1000.0  # m: a position farther from home is no fix yet


@dataclass
class Run:
    """One backend's link, setpoint path and samples (time s, ENU position m, velocity m/s),
    and the phases flown (name -> start, end s)."""

    link: MavlinkLink
    frame: SwarmFrame
    form: SetpointForm
    launched: float
    samples: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)
    phases: dict[str, tuple[float, float]] = field(default_factory=dict)
    events: list[tuple[float, str]] = field(default_factory=list)
    _seen: dict[str, Any] = field(default_factory=dict)
    _texts: int = 0

    def watch(self) -> None:
        """Log each change of what the autopilot says about its readiness (s from the
        launch): HEARTBEAT state, GPS fix type, a valid position, EKF flags, the SYS_STATUS
        pre-arm bit, armed, and every STATUSTEXT."""
        link = self.link
        h = link.health
        now = round(time.monotonic() - self.launched, 2)
        prearm = (None if h.sensors_health is None
                  else bool(h.sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK))
        for name, value in (("system_status", getattr(link, "system_status", None)),
                            ("gps fix", h.gps_fix_type), ("position", link.fix is not None),
                            ("ekf flags", None if h.ekf_flags is None else f"{h.ekf_flags:#06x}"),
                            ("pre-arm bit", prearm), ("armed", link.armed)):
            if value is not None and self._seen.get(name) != value:
                self._seen[name] = value
                self.events.append((now, f"{name} {value}"))
        count = link.stats.counts.get("STATUSTEXT", 0)
        fresh = min(count - self._texts, len(link.statustext))
        self._texts = count
        if fresh > 0:
            self.events += [(now, f"STATUSTEXT {t}") for t in list(link.statustext)[-fresh:]]

    def state(self) -> tuple[np.ndarray, np.ndarray] | None:
        fix = self.link.fix
        if fix is None:
            return None
        return self.frame.to_enu(fix.lat, fix.lon, fix.alt), NED_TO_ENU @ fix.velocity_ned

    def fly(self, seconds: float, command: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
            raw: bool = False) -> None:
        """For ``seconds``, sample and send ``command(position, velocity)`` (ENU m/s^2) at
        RATE (raw acceleration-only, or the agent's form); ``None`` sends nothing."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.link.poll()
            self.watch()
            got = self.state()
            if got is not None:
                self.samples.append((time.monotonic(), *got))
                if command is not None:
                    accel = command(*got)
                    if raw:
                        self.link.send_accel_ned(ENU_TO_NED @ accel)
                    else:
                        self.form.send(self.link, accel, got[0], got[1], time.monotonic())
            time.sleep(1.0 / RATE)

    def since(self, t0: float) -> list[tuple[float, np.ndarray, np.ndarray]]:
        return [s for s in self.samples if s[0] >= t0]

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Record the time span of the phase flown inside the block."""
        t0 = time.monotonic()
        yield
        self.phases[name] = (t0, time.monotonic())

    def traces(self) -> dict[str, list[list[float]]]:
        """Each phase's samples: [t s from its start, position m from where it began (E, N,
        U), velocity m/s (E, N, U)], rounded for JSON."""
        out: dict[str, list[list[float]]] = {}
        for name, (t0, t1) in self.phases.items():
            rows = [s for s in self.samples if t0 <= s[0] <= t1]
            if not rows:
                continue
            p0 = rows[0][1]
            out[name] = [[round(t - t0, 3), *np.round(p - p0, 3).tolist(),
                          *np.round(v, 3).tolist()] for t, p, v in rows]
        return out


def _hold(point: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    return lambda p, v: KP * (point - p) - KD * v


def _arm(run: Run, keep: Callable[[np.ndarray, np.ndarray], np.ndarray] | None) -> float:
    """Arm, trying every ARM_EVERY s; the seconds from the launch to armed."""
    deadline = time.monotonic() + ARM_TIMEOUT
    while not run.link.armed:
        if time.monotonic() > deadline:
            raise RuntimeError(f"not armable within {ARM_TIMEOUT:g} s: "
                               f"{list(run.link.statustext)[-3:]}")
        run.link.arm()
        end = time.monotonic() + ARM_EVERY
        while time.monotonic() < end and not run.link.armed:
            run.fly(0.1, keep)
    armed = time.monotonic() - run.launched
    run.fly(0.5, keep)
    return armed


def _wait_fix(run: Run) -> np.ndarray:
    """The first plausible position (ENU m; ArduPilot sends lat/lon 0 before its GPS)."""
    while True:
        got = run.state()
        if got is not None and float(np.linalg.norm(got[0])) < MAX_HOME_DISTANCE:
            return got[0]
        run.fly(0.2, None)


def sequence(run: Run, altitude: float, steps: list[tuple[str, float]], step_s: float,
             silence: float) -> dict[str, Any]:
    """Fly the bench sequence on ``run``; return its figures (see the module docstring)."""
    link = run.link
    link.wait_heartbeat(60.0)
    for message, rate in ((mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, RATE),
                          (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
                          (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2.0),
                          (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0),
                          (mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 2.0)):
        link.request_interval(message, rate)
    px4 = link.flavour == link_modes.PX4
    figures: dict[str, Any] = {}
    if px4:
        ground = _wait_fix(run)
        top = ground + np.array([0.0, 0.0, altitude])
        run.fly(1.5, _hold(ground))
        link.wait(link.set_mode("OFFBOARD"), 10.0)
        figures["armable after s"] = round(_arm(run, _hold(ground)), 1)
        with run.phase("takeoff"):
            t0 = time.monotonic()
            run.fly(20.0, _hold(top))
    else:
        ground = _wait_fix(run)  # after the init: Copter replaces a mode set during it
        link.wait(link.param_set("GUID_OPTIONS", 48, mavlink.MAV_PARAM_TYPE_INT32), 10.0)
        link.wait(link.set_mode("GUIDED"), 10.0)
        figures["armable after s"] = round(_arm(run, None), 1)
        top = ground + np.array([0.0, 0.0, altitude])
        pending = link.takeoff(altitude)
        with run.phase("takeoff"):
            t0 = time.monotonic()
            run.fly(15.0, None)
            pending.check()
            run.fly(5.0, _hold(top))
    climb = np.array([(t - t0, p[2] - ground[2]) for t, p, _ in run.since(t0)])
    figures["takeoff"] = _step_figures(climb, altitude)
    for name, accel in steps:
        here = run.state()[0]  # type: ignore[index]
        run.fly(4.0, _hold(here))
        push = np.array([0.0, accel, 0.0])
        key = f"step {accel:g} m/s^2 {name}"
        with run.phase(key):
            run.fly(step_s, lambda p, v, push=push, z=here[2]: push + np.array(
                [0.0, 0.0, KP * (z - p[2]) - KD * v[2]]), raw=name == "raw")
            figures[key] = {"v_north": round(float(run.state()[1][1]), 2),  # type: ignore[index]
                            "ideal": round(accel * step_s, 2)}
            run.fly(6.0, _hold(run.state()[0]))  # type: ignore[index]
    with run.phase("setpoints stopped"):
        run.fly(silence, None)
    speed = float(np.linalg.norm(run.state()[1][:2]))  # type: ignore[index]
    figures["setpoints stopped"] = {"mode": link.mode, "speed": round(speed, 2)}
    t_land = time.monotonic()
    link.wait(link.set_mode("LAND"), 10.0)
    with run.phase("land"):
        while link.armed and time.monotonic() - t_land < 90.0:
            run.fly(0.5, None)
    figures["land to disarmed s"] = (round(time.monotonic() - t_land, 1)
                                     if not link.armed else None)
    return {"figures": figures, "traces": run.traces(), "events": run.events}


def _step_figures(trace: np.ndarray, target: float) -> dict[str, float | None]:
    """Rise time 10-90 % (s), overshoot (m) and final error (m, last 2 s) of a climb."""
    if len(trace) == 0:
        return {"rise_s": None, "overshoot_m": None, "steady_m": None}
    t, z = trace[:, 0], trace[:, 1]

    def first(level: float) -> float:
        above = np.nonzero(z >= level)[0]
        return float(t[above[0]]) if len(above) else math.nan

    rise = first(0.9 * target) - first(0.1 * target)
    last = z[t >= t[-1] - 2.0]
    return {"rise_s": None if math.isnan(rise) else round(rise, 2),
            "overshoot_m": round(float(max(z.max() - target, 0.0)), 2),
            "steady_m": round(float(last.mean() - target), 2)}


def _backend(kind: str, firmware: bool, folder: Path, args: argparse.Namespace,
             ) -> dict[str, Any]:
    frame = SwarmFrame(HOME.lat, HOME.lon, HOME.alt)
    steps = [("raw", a) for a in (1.0, 3.0)]
    if kind == PX4:
        steps += [("agent", a) for a in (1.0, 3.0)]
    launched = time.monotonic()
    if firmware:
        with running_firmware(kind, [HOME], folder) as fleet:
            vehicle = fleet.vehicles[0]
            run = Run(MavlinkLink(vehicle.connection, sysid=vehicle.sysid), frame,
                      setpoint_form_for(FLAVOUR[kind], frame), launched)
            try:
                return sequence(run, args.altitude, steps, args.step, args.silence)
            finally:
                run.link.close()
    from vehicle_sim import Home as SimHome  # the bench, not the agent, knows vehicle_sim
    from vehicle_sim.testing import running_fleet

    params = _params_of(FLAVOUR[kind], dict(args.vehicle_param))
    with running_fleet(1, FLAVOUR[kind], 1, boot_time=_default_boot(FLAVOUR[kind]),
                       home=SimHome(HOME.lat, HOME.lon, HOME.alt), params=params) as sim:
        run = Run(MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", sysid=1), frame,
                  setpoint_form_for(FLAVOUR[kind], frame), launched)
        try:
            return sequence(run, args.altitude, steps, args.step, args.silence)
        finally:
            run.link.close()


def _param_table(flavour: str) -> dict[str, float]:
    """vehicle_sim's parameter defaults of ``flavour``, by name."""
    from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS

    return {spec.name: spec.default
            for spec in (PX4_PARAMS if flavour == "px4" else ARDUPILOT_PARAMS)}


def _default_boot(flavour: str) -> float:
    """vehicle_sim's own SIM_BOOT_TIME for ``flavour`` (the firmware's, as measured)."""
    return _param_table(flavour)["SIM_BOOT_TIME"]


def _params_of(flavour: str, params: dict[str, float]) -> dict[str, float]:
    """The ``--vehicle-param`` values ``flavour`` has (MPC_* are PX4's only, say)."""
    names = _param_table(flavour)
    return {k: v for k, v in params.items() if k in names}


def trajectory_rms(a: list[list[float]], b: list[list[float]]) -> dict[str, float] | None:
    """RMS differences between two phase traces (rows of t, E, N, U, vE, vN, vU): position
    (m, each from where its phase began) and velocity (m/s), ``b`` interpolated at
    ``a``'s times over the span both cover; None without overlap."""
    ta, tb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(ta) < 2 or len(tb) < 2:
        return None
    keep = ta[:, 0] <= tb[-1, 0]
    ta = ta[keep]
    if len(ta) < 2:
        return None
    tb_at = np.column_stack([np.interp(ta[:, 0], tb[:, 0], tb[:, k]) for k in range(1, 7)])
    dp = ta[:, 1:4] - tb_at[:, 0:3]
    dv = ta[:, 4:7] - tb_at[:, 3:6]
    return {"position_m": round(float(np.sqrt(np.mean(np.sum(dp ** 2, axis=1)))), 3),
            "velocity_ms": round(float(np.sqrt(np.mean(np.sum(dv ** 2, axis=1)))), 3)}


def compare(firmware: dict[str, Any], sim: dict[str, Any]) -> dict[str, Any]:
    """Per phase, the RMS between the firmware's and vehicle_sim's trajectories, and their
    mean over the phases."""
    out: dict[str, Any] = {}
    for name, trace in firmware.get("traces", {}).items():
        other = sim.get("traces", {}).get(name)
        if other is not None:
            out[name] = trajectory_rms(trace, other)
    rated = [r for r in out.values() if r is not None]
    if rated:
        out["mean"] = {k: round(float(np.mean([r[k] for r in rated])), 3)
                       for k in ("position_m", "velocity_ms")}
    return out


def flock(kind: str, args: argparse.Namespace) -> dict[str, Any]:
    """``sitl`` from the same initial states flown by the firmware and by vehicle_sim: the
    final positions' RMS difference and shape RMS (centroids removed), m, and the metrics
    of each run."""
    from rich.console import Console

    from swarm_bridge.bench.sitl import _final_difference
    from swarm_bridge.config import load_config
    from swarm_bridge.scenario import draw_initial
    from swarm_bridge.sitl.run import SitlRun

    console = Console()
    runs: dict[str, Any] = {}
    for vehicles in (kind, "sim"):
        overrides: dict[str, Any] = {
            "swarm.n": args.flock, "swarm.seed": 1, "sim.duration": args.flock_duration,
            "sitl.vehicles": vehicles, "sitl.flavour": FLAVOUR[kind], "sitl.tlogs": False,
            "sitl.takeoff_timeout": 180.0, "agent.arm_timeout": 150.0}
        if vehicles == "sim":
            overrides["sitl.vehicle_params"] = [f"{k}={v:g}" for k, v in
                                                _params_of(FLAVOUR[kind],
                                                           dict(args.vehicle_param)).items()]
        config = load_config(args.flock_config, overrides)
        sysids, initial = draw_initial(config)
        out = args.flock_out / f"{kind}-{vehicles}"
        runs[vehicles] = SitlRun(config, args.flock_config, overrides, sysids, initial, out,
                                 seed=1, console=console, live=False).run()
    dim = 2
    fw, sim = runs[kind], runs["sim"]
    return {"n": args.flock, "duration_s": args.flock_duration,
            "difference": _final_difference(fw.recording.states[-1, :, :dim],
                                            sim.recording.states[-1, :, :dim]),
            "metrics": {"firmware": fw.metrics.to_json(), "vehicle_sim": sim.metrics.to_json()}}


def register(kinds: argparse._SubParsersAction) -> None:
    parser = kinds.add_parser("firmware", help="firmware vs vehicle_sim, same commands",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kinds", nargs="+", choices=(ARDUCOPTER, PX4),
                        default=[ARDUCOPTER, PX4], help="autopilots to compare")
    parser.add_argument("--altitude", type=float, default=10.0, help="take-off height (m)")
    parser.add_argument("--step", type=float, default=2.0, help="step duration (s)")
    parser.add_argument("--silence", type=float, default=8.0,
                        help="seconds without setpoints before reading the result")
    parser.add_argument("--vehicle-param", type=name_value, action="append", default=[],
                        metavar="NAME=VALUE",
                        help="a vehicle_sim parameter (repeatable), e.g. SIM_DRAG=0.25; "
                             "each flavour takes the names it has")
    parser.add_argument("--firmware-from", type=Path, default=None, metavar="JSON",
                        help="take the firmware's figures and trajectories from an earlier "
                             "--out instead of flying it again (for tuning vehicle_sim)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write figures, trajectories and RMS as JSON")
    parser.add_argument("--flock", type=int, default=0, metavar="N",
                        help="also fly N agents with `sitl` on the firmware and on vehicle_sim "
                             "from the same initial states (0 = no)")
    parser.add_argument("--flock-duration", type=float, default=60.0,
                        help="s of flocking of those runs")
    parser.add_argument("--flock-config", type=Path, default=Path("configs/aggregation.toml"))
    parser.add_argument("--flock-out", type=Path, default=Path("runs/bench-firmware"))
    parser.add_argument("--no-steps", action="store_true",
                        help="skip the command sequence (only the --flock runs)")
    parser.set_defaults(func=run_bench)


def run_bench(args: argparse.Namespace) -> int:
    earlier = json.loads(args.firmware_from.read_text()) if args.firmware_from else {}
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-firmware-") as tmp:
        for kind in args.kinds:
            if args.no_steps:
                results[kind] = {"vehicle_sim": {"figures": {}}, "firmware": {}, "rms": {}}
                continue
            sim = _backend(kind, False, Path(tmp), args)
            if kind in earlier:
                firmware = earlier[kind]["firmware"]
            else:
                reason = missing_reason(kind)
                firmware = ({"skipped": reason} if reason else
                            _backend(kind, True, Path(tmp), args))
            results[kind] = {"vehicle_sim": sim, "firmware": firmware,
                             "rms": compare(firmware, sim),
                             "vehicle_params": dict(args.vehicle_param)}
    if args.flock:
        for kind in args.kinds:
            if missing_reason(kind) is None:
                results[kind]["flock"] = flock(kind, args)
    for kind, pair in results.items():
        fw, vs = pair["firmware"], pair["vehicle_sim"]
        print(f"== {kind}: firmware | vehicle_sim")
        for key, value in vs["figures"].items():
            print(f"  {key:26s} {fw.get('figures', fw).get(key, '-')!s:52s} {value}")
        for name, backend in (("firmware", fw), ("vehicle_sim", vs)):
            print(f"== {kind}: {name} readiness until armed (s from launch)")
            armed = next((t for t, e in backend.get("events", []) if e == "armed True"), None)
            for t, event in backend.get("events", []):
                if armed is None or t <= armed or event.startswith("ekf flags"):
                    print(f"  {t:7.2f} {event}")
        print(f"== {kind}: RMS firmware - vehicle_sim (position m, velocity m/s)")
        for key, value in pair["rms"].items():
            print(f"  {key:26s} {value}")
        if "flock" in pair:
            print(f"== {kind}: flock, sitl firmware vs vehicle_sim: {pair['flock']}")
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=1))
    return 0
