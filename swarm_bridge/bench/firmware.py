"""``swarm-bridge bench firmware``: the same command sequence on the real firmware and on
vehicle_sim's matching flavour, side by side.

Per autopilot (ArduCopter SITL vs vehicle_sim ``ardupilot``, PX4 SIH vs vehicle_sim
``px4``), one vehicle flies: take-off to ``--altitude`` (ArduCopter: GUID_OPTIONS 48,
GUIDED, arm, NAV_TAKEOFF; PX4: OFFBOARD on the agent's setpoints, arm, climb), hover,
acceleration steps north of 1 and 3 m/s^2 for ``--step`` s each from hover (raw
acceleration-only setpoints, and for PX4 also the agent's setpoint form), the setpoints
stopped, LAND. Reported per backend:

- take-off: rise time (10 -> 90 % of the climb, s), overshoot (m), steady-state error
  over the last 2 s of the hover (m);
- each step: the north velocity at its end (m/s) against the ideal ``a * step``;
- setpoints stopped: the mode and horizontal speed (m/s) ``--silence`` s later;
- LAND: seconds from the command to disarmed.

Hover and braking use a PD on position through the same setpoint path (ENU m, m/s,
m/s^2). Both backends run at real time; one vehicle each, one after the other.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections.abc import Callable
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

HOME = Home(47.397742, 8.545594, 488.0)
FLAVOUR = {ARDUCOPTER: "ardupilot", PX4: "px4"}
RATE = 20.0  # Hz, setpoints and samples
KP, KD = 1.0, 2.0  # 1/s^2, 1/s: the hover / brake PD
ARM_EVERY = 2.0  # s between arm attempts
ARM_TIMEOUT = 120.0  # s


@dataclass
class Run:
    """One backend's link, setpoint path and samples (time s, ENU position m, velocity m/s)."""

    link: MavlinkLink
    frame: SwarmFrame
    form: SetpointForm
    samples: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)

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


def _hold(point: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    return lambda p, v: KP * (point - p) - KD * v


def _arm(run: Run, keep: Callable[[np.ndarray, np.ndarray], np.ndarray] | None) -> None:
    deadline = time.monotonic() + ARM_TIMEOUT
    while not run.link.armed:
        if time.monotonic() > deadline:
            raise RuntimeError(f"not armable within {ARM_TIMEOUT:g} s: "
                               f"{list(run.link.statustext)[-3:]}")
        pending = run.link.arm()
        end = time.monotonic() + ARM_EVERY
        while time.monotonic() < end and not run.link.armed:
            run.fly(0.1, keep)
        if pending.done and pending.error is None:
            run.fly(0.5, keep)


def sequence(run: Run, altitude: float, steps: list[tuple[str, float]], step_s: float,
             silence: float) -> dict[str, Any]:
    """Fly the bench sequence on ``run``; return its figures (see the module docstring)."""
    link = run.link
    link.wait_heartbeat(60.0)
    for message, rate in ((mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, RATE),
                          (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0)):
        link.request_interval(message, rate)
    while run.state() is None:
        run.fly(0.2, None)
    ground = run.state()[0]  # type: ignore[index]
    top = ground + np.array([0.0, 0.0, altitude])
    px4 = link.flavour == link_modes.PX4
    if px4:
        run.fly(1.5, _hold(top))
        link.wait(link.set_mode("OFFBOARD"), 10.0)
        _arm(run, _hold(top))
        t0 = time.monotonic()
        run.fly(20.0, _hold(top))
    else:
        link.wait(link.param_set("GUID_OPTIONS", 48, mavlink.MAV_PARAM_TYPE_INT32), 10.0)
        link.wait(link.set_mode("GUIDED"), 10.0)
        _arm(run, None)
        pending = link.takeoff(altitude)
        t0 = time.monotonic()
        run.fly(15.0, None)
        pending.check()
        run.fly(5.0, _hold(top))
    climb = np.array([(t - t0, p[2] - ground[2]) for t, p, _ in run.since(t0)])
    figures: dict[str, Any] = {"takeoff": _step_figures(climb, altitude)}
    for name, accel in steps:
        here = run.state()[0]  # type: ignore[index]
        run.fly(4.0, _hold(here))
        push = np.array([0.0, accel, 0.0])
        run.fly(step_s, lambda p, v, push=push, z=here[2]: push + np.array(
            [0.0, 0.0, KP * (z - p[2]) - KD * v[2]]), raw=name == "raw")
        figures[f"step {accel:g} m/s^2 {name}"] = {
            "v_north": round(float(run.state()[1][1]), 2),  # type: ignore[index]
            "ideal": round(accel * step_s, 2)}
        run.fly(6.0, _hold(run.state()[0]))  # type: ignore[index]
    run.fly(silence, None)
    speed = float(np.linalg.norm(run.state()[1][:2]))  # type: ignore[index]
    figures["setpoints stopped"] = {"mode": link.mode, "speed": round(speed, 2)}
    t_land = time.monotonic()
    link.wait(link.set_mode("LAND"), 10.0)
    while link.armed and time.monotonic() - t_land < 90.0:
        run.fly(0.5, None)
    figures["land to disarmed s"] = (round(time.monotonic() - t_land, 1)
                                     if not link.armed else None)
    return figures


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
    if firmware:
        with running_firmware(kind, [HOME], folder) as fleet:
            vehicle = fleet.vehicles[0]
            run = Run(MavlinkLink(vehicle.connection, sysid=vehicle.sysid), frame,
                      setpoint_form_for(FLAVOUR[kind], frame))
            try:
                return sequence(run, args.altitude, steps, args.step, args.silence)
            finally:
                run.link.close()
    from vehicle_sim import Home as SimHome  # the bench, not the agent, knows vehicle_sim
    from vehicle_sim.testing import running_fleet

    with running_fleet(1, FLAVOUR[kind], 1, home=SimHome(HOME.lat, HOME.lon, HOME.alt)) as sim:
        run = Run(MavlinkLink(f"udpout:127.0.0.1:{sim.port(0)}", sysid=1), frame,
                  setpoint_form_for(FLAVOUR[kind], frame))
        try:
            return sequence(run, args.altitude, steps, args.step, args.silence)
        finally:
            run.link.close()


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
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    parser.set_defaults(func=run_bench)


def run_bench(args: argparse.Namespace) -> int:
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-firmware-") as tmp:
        for kind in args.kinds:
            reason = missing_reason(kind)
            results[kind] = {"vehicle_sim": _backend(kind, False, Path(tmp), args),
                             "firmware": ({"skipped": reason} if reason else
                                          _backend(kind, True, Path(tmp), args))}
    for kind, pair in results.items():
        print(f"== {kind}: firmware | vehicle_sim")
        for key in pair["vehicle_sim"]:
            print(f"  {key:24s} {pair['firmware'].get(key, '-')!s:48s} {pair['vehicle_sim'][key]}")
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=2))
    return 0
