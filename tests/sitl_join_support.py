"""A swarm of two ``sitl --join`` parts and one ``swarm-bridge router``, as separate processes.

Shared by the loopback and the network-namespace tests. Each process may run under a
command prefix (``ip netns exec NS``); each is started in its own process group, its
output drained by a thread, and :meth:`Swarm.close` takes every group down.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from share_util import subprocess_env, swarm_bridge_cmd

from swarm_bridge.metrics import component_count
from swarm_bridge.report import read_trajectory_csv
from swarm_bridge.scenario import read_initial_csv

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "configs" / "aggregation.toml"
C = 30.0
"""m, the neighbourhood range of configs/aggregation.toml."""
# Two groups of three, 45 m apart: more than c = 30 m, less than b = 80 m. Each group is
# one part of the swarm: the parts become one flock only through the router.
PART_A = """sysid,x,y,vx,vy
1,-25.0,0.0,0,0
2,-25.0,14.0,0,0
3,-13.0,7.0,0,0
"""
PART_B = """sysid,x,y,vx,vy
4,20.0,-10.0,0,0
5,20.0,5.0,0,0
6,32.0,-2.0,0,0
"""


def processes_mentioning(text: str) -> list[int]:
    """PIDs of live processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


def run_to_end(argv: Sequence[str], cwd: Path, timeout: float) -> tuple[int, str]:
    """Run ``argv`` (a ``sitl`` command) in a session of its own until it exits; its exit
    code and stderr. On ``timeout`` the whole process group is SIGKILLed (not only sitl)
    and ``subprocess.TimeoutExpired`` propagates."""
    proc = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, stderr


class Process:
    """A child in its own process group whose combined output is kept (and searchable)."""

    def __init__(self, argv: Sequence[str]) -> None:
        self.proc = subprocess.Popen(list(argv), cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     text=True, env=subprocess_env(), start_new_session=True)
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._changed:
                self.lines.append(line.rstrip())
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, text: str, timeout: float) -> None:
        """Block until a line containing ``text``; AssertionError on exit or timeout."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not any(text in line for line in self.lines):
                left = deadline - time.monotonic()
                assert left > 0, f"no {text!r} within {timeout:g} s:\n{self.output[-3000:]}"
                assert self.proc.poll() is None or self._reader.is_alive(), \
                    f"exited ({self.proc.returncode}) before {text!r}:\n{self.output[-3000:]}"
                self._changed.wait(min(left, 0.5))

    def stop(self, sig: signal.Signals = signal.SIGKILL) -> None:
        """Signal the whole group (if still running) and reap the child."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10.0)
        self._reader.join(timeout=5.0)


@dataclass(frozen=True)
class Part:
    """One ``sitl --join`` run: where it writes and how it is started."""

    out: Path
    initial: Path
    sysid_base: int
    flavour: str
    prefix: tuple[str, ...] = ()


def sitl_join_argv(part: Part, endpoint: str, duration: float) -> list[str]:
    return [*part.prefix, *swarm_bridge_cmd(
        "sitl", "--config", str(CONFIG), "--initial", str(part.initial),
        "--join", endpoint, "--sysid-base", str(part.sysid_base), "--duration", str(duration),
        "--flavour", part.flavour, "--workers", "1", "--out", str(part.out), "--no-live")]


def make_parts(tmp: Path, prefix_a: tuple[str, ...] = (),
               prefix_b: tuple[str, ...] = ()) -> tuple[Part, Part]:
    """The two parts of the test swarm: sysids 1-3 (ArduPilot) and 4-6 (PX4)."""
    parts = []
    for name, text, base, flavour, prefix in (("a", PART_A, 1, "ardupilot", prefix_a),
                                              ("b", PART_B, 4, "px4", prefix_b)):
        initial = tmp / f"initial-{name}.csv"
        initial.write_text(text)
        parts.append(Part(tmp / f"part-{name}", initial, base, flavour, prefix))
    return parts[0], parts[1]


def fly_joined_swarm(started: list[Process], parts: Sequence[Part], *,
                     routers: Sequence[Sequence[str]], halves_connect: Sequence[str],
                     command: Sequence[str], duration: float) -> tuple[list[Process],
                                                                      list[Process]]:
    """Start the routers (in order: a later one may link to an earlier one), both parts
    (part k joins ``halves_connect[k]``), wait until both are airborne and waiting, send
    ``command start`` (``command``: its argv), and wait for both parts to finish.

    Every process is appended to ``started`` as it starts, so that the caller stops them
    all (in a ``finally``) whatever fails here. Returns the routers and the parts."""
    for argv in routers:
        started.append(Process(argv))
        started[-1].wait_for("swarm-bridge router: ready", 60.0)
    for part, endpoint in zip(parts, halves_connect, strict=True):
        started.append(Process(sitl_join_argv(part, endpoint, duration)))
    running = started[len(routers):]
    for proc in running:
        proc.wait_for("waiting for start", 300.0)
    for proc in running:
        assert "start sent" not in proc.output  # a joined part never starts the swarm itself
    sent = subprocess.run(list(command), capture_output=True, text=True, timeout=60,
                          env=subprocess_env(), cwd=ROOT, check=False)
    assert sent.returncode == 0, sent.stdout + sent.stderr
    for proc in running:
        proc.wait_for("the swarm started, 6 members", 60.0)
    for proc in running:
        code = proc.proc.wait(timeout=duration + 180.0)
        proc.stop()
        assert code == 0, proc.output[-4000:]
    return started[:len(routers)], running


def stop_routers(routers: Sequence[Process]) -> None:
    """SIGINT every router; each must stop cleanly."""
    for router in routers:
        router.stop(signal.SIGINT)
        assert router.proc.returncode == 0, router.output


def check_one_flock(parts: Sequence[Part]) -> np.ndarray:
    """Assert that the parts' own trajectories together form one flock at the end, the
    parts having started as two groups (their ``initial.csv``: a part's first sample may
    come seconds after the start when its link is lossy), and that each part measured the
    whole swarm; returns the union of the final ENU positions (6, 3)."""
    finals, firsts = [], []
    for part, sysids in zip(parts, ([1, 2, 3], [4, 5, 6]), strict=True):
        _, own, states = read_trajectory_csv(part.out / "trajectory.csv")
        assert list(own) == sysids
        initial_ids, initial = read_initial_csv(part.out / "initial.csv", 2)
        assert list(initial_ids) == sysids
        firsts.append(initial[:, :2])
        finals.append(states[-1, :, :3])
        _, swarm, _ = read_trajectory_csv(part.out / "swarm-trajectory.csv")
        assert list(swarm) == [1, 2, 3, 4, 5, 6]
        metrics = json.loads((part.out / "metrics.json").read_text())
        assert metrics["n"] == 6
        capacity = json.loads((part.out / "sitl.json").read_text())
        assert capacity["sysids"] == sysids and capacity["swarm_sysids"] == [1, 2, 3, 4, 5, 6]
        assert capacity["agents_reporting"] == 3
    assert component_count(np.concatenate(firsts), C) == 2
    final = np.concatenate(finals)
    assert component_count(final[:, :2], C) == 1
    return final
