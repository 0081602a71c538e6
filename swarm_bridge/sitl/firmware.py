"""Real autopilot firmware as SITL vehicles: ArduCopter SITL and PX4 SIH processes.

Wiring, like :mod:`swarm_bridge.sitl.processes`: :func:`start_firmware` starts one
firmware process per home, each in its own working directory under a given folder (the
firmware writes its parameters, logs and terrain there; the firmware's own folder is
never written), with an instance number claimed by :func:`claim_instances`, and returns a
:class:`FirmwareFleet` giving the pymavlink connection string of every vehicle.
:meth:`FirmwareFleet.stop` sends SIGTERM to each process group, then SIGKILL after a grace
period, and gives the instance numbers back.

Instance numbers are claimed race-free across processes (pytest-xdist workers, other
runs on the machine): instance ``i`` of a kind is held by an exclusive ``flock`` on
``<INSTANCE_LOCKS>/<kind>-<i>.lock``, taken without blocking and kept by the starting
process until its firmware is stopped (the kernel drops it when that process dies, and
the firmware children die with their parent), so no two claims get the same number. A
claimed number is also probed (its ports free; for PX4 no running PX4 holding
``/tmp/px4_lock-N``), which passes over firmware started without the lock.

Binaries: ``SWARM_BRIDGE_ARDUCOPTER`` (the ``arducopter`` SITL executable; the
``copter.parm`` beside it is loaded as defaults) and ``SWARM_BRIDGE_PX4`` (the ``bin/px4``
of a ``px4_sitl`` build with SIH; its ROMFS is the ``etc/`` beside ``bin/``), else the
builds in the ``shared/`` folder beside the repository. PX4's startup script calls its
modules through ``px4-<module>`` command links; they are made afresh under the folder
(a copied build may have lost them) and put first on the ``PATH``.

Ports per instance ``i`` (the firmware's own conventions, fixed by the instance):

- ArduCopter: SERIAL0 TCP ``5760 + 10 i`` (the agent), SERIAL1 ``5762 + 10 i``
  (an observer), SERIAL2 ``5763 + 10 i``; sysid ``i + 1`` unless given.
- PX4: the offboard link sends to UDP ``14540 + i`` (the agent listens there) and binds
  ``14580 + i``; the GCS link binds ``18570 + i`` (an observer sends to it); the SIH
  display link binds ``19450 + i``; ``MAV_SYS_ID = i + 1``. Instances 0-9 only: from 10
  on every PX4 instance sends to the same port 14549.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import socket
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from swarm_bridge.sitl.processes import Child, stop_all

ARDUCOPTER = "arducopter"
PX4 = "px4"
KINDS = (ARDUCOPTER, PX4)
ENV_BINARY = {ARDUCOPTER: "SWARM_BRIDGE_ARDUCOPTER", PX4: "SWARM_BRIDGE_PX4"}
SHARED = Path(__file__).resolve().parents[3] / "shared"
"""The folder beside the repository that holds the prebuilt firmware."""
DEFAULT_BINARY = {ARDUCOPTER: SHARED / "ardupilot" / "arducopter",
                  PX4: SHARED / "px4" / "bin" / "px4"}
PX4_ENV = {"PX4_SYS_AUTOSTART": "10040", "PX4_SIMULATOR": "sihsim",
           "PX4_SIM_MODEL": "sihsim_quadx"}
"""PX4's SIH quadrotor airframe (10040 sihsim_quadx), as its ``run_px4.sh`` sets it."""
PX4_MAX_INSTANCES = 10
"""PX4 instances 0-9: from 10 on every instance's offboard link sends to UDP 14549."""
ARDUCOPTER_MAX_INSTANCES = 100
INSTANCE_WAIT_ENV = "SWARM_BRIDGE_INSTANCE_WAIT"
"""s :func:`start_firmware` waits for enough free instance numbers (default 0: none)."""
INSTANCE_RETRY = 1.0  # s between claims while waiting
INSTANCE_LOCKS = Path("/tmp/swarm-bridge-firmware")
"""Where the instance lock files are: one machine-wide folder, as PX4's ``/tmp/px4_lock-N``."""
STOP_GRACE = 5.0  # s between SIGTERM and SIGKILL


@dataclass(frozen=True)
class Home:
    """A vehicle's start point: WGS-84 latitude and longitude (deg), altitude AMSL (m),
    heading (deg from north)."""

    lat: float
    lon: float
    alt: float
    heading: float = 0.0


@dataclass
class FirmwareVehicle:
    """One running firmware process.

    ``connection`` is the pymavlink string an agent flies with; ``observer`` a second
    link to the same autopilot for a ground station or a test.
    """

    kind: str
    instance: int
    sysid: int
    home: Home
    workdir: Path
    connection: str
    observer: str
    child: Child


class InstanceClaim:
    """Instance numbers of one kind held by this process (see :func:`claim_instances`)
    until :meth:`release`."""

    def __init__(self, kind: str, locks: dict[int, int]) -> None:
        self.kind = kind
        self._locks = locks  # instance -> the descriptor holding its flock

    @property
    def instances(self) -> list[int]:
        """The claimed instance numbers, lowest first."""
        return sorted(self._locks)

    def release(self) -> None:
        """Give every number back (closing a descriptor drops its lock); idempotent."""
        while self._locks:
            os.close(self._locks.popitem()[1])


@dataclass
class FirmwareFleet:
    """Firmware vehicles started by :func:`start_firmware`; stop them with :meth:`stop`."""

    kind: str
    vehicles: list[FirmwareVehicle] = field(default_factory=list)
    claim: InstanceClaim | None = None
    """The instance numbers the vehicles run on, held until the fleet is stopped."""

    @property
    def connections(self) -> list[str]:
        """The agent connection string of every vehicle, in home order."""
        return [v.connection for v in self.vehicles]

    def running(self) -> bool:
        """Every firmware process is still alive."""
        return all(v.child.running() for v in self.vehicles)

    def stop(self, grace: float = STOP_GRACE) -> None:
        """SIGTERM every process group, SIGKILL those alive ``grace`` s later; reap all;
        then give the instance numbers back."""
        stop_all([v.child for v in self.vehicles], grace)
        self.release()

    def release(self) -> None:
        """Give the instance numbers back, for a caller that stopped the processes itself."""
        if self.claim is not None:
            self.claim.release()


class FirmwareMissingError(RuntimeError):
    """The firmware binary is not there; the message says where it was looked for."""


def firmware_binary(kind: str, override: str | os.PathLike[str] | None = None) -> Path:
    """The executable for ``kind`` (``arducopter`` or ``px4``): ``override``, else the
    ``SWARM_BRIDGE_ARDUCOPTER`` / ``SWARM_BRIDGE_PX4`` variable, else the shared build.

    Raises
    ------
    ValueError
        For an unknown kind.
    FirmwareMissingError
        When that file does not exist or is not executable.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown firmware {kind!r}; known: {', '.join(KINDS)}")
    chosen = override or os.environ.get(ENV_BINARY[kind]) or DEFAULT_BINARY[kind]
    path = Path(chosen).expanduser().resolve()
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FirmwareMissingError(f"no {kind} firmware at {path} (set {ENV_BINARY[kind]} to a "
                              f"build of your own)")
    return path


def missing_reason(kind: str) -> str | None:
    """Why ``kind``'s firmware cannot run here (None when it can): for test skips."""
    try:
        firmware_binary(kind)
    except FirmwareMissingError as exc:
        return str(exc)
    return None


PX4_SIGNING_MARKERS = (b"MAV_SIGN_CFG", b"mavlink-signing-key", b"mavlink/.secret")
"""Strings a PX4 binary with MAVLink signing holds (PX4-Autopilot pull request #25284,
first released in v1.17): the ``MAV_SIGN_CFG`` parameter's name, and the key file of
``mavlink_sign_control.h`` (``mavlink-signing-key.bin``, before that ``.secret``)."""


def signing_missing_reason(kind: str) -> str | None:
    """Why ``kind``'s firmware cannot sign MAVLink 2 (None when it can), from its binary.

    ArduCopter signs (``GCS_Signing.cpp``). A PX4 build signs when its binary holds one
    of :data:`PX4_SIGNING_MARKERS`; PX4 v1.16 holds none of them and ignores
    SETUP_SIGNING.

    Raises
    ------
    FirmwareMissingError
        Without the binary (ask :func:`missing_reason` first).
    """
    if kind != PX4:
        return None
    binary = firmware_binary(kind)
    image = binary.read_bytes()
    if any(marker in image for marker in PX4_SIGNING_MARKERS):
        return None
    markers = ", ".join(m.decode() for m in PX4_SIGNING_MARKERS)
    return (f"the PX4 at {binary} has no MAVLink signing: none of {markers} is in the "
            "binary (the signing code and its parameter came with PX4-Autopilot pull "
            "request #25284, first in v1.17; v1.16 ignores SETUP_SIGNING)")


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _px4_lock_free(instance: int) -> bool:
    """No running PX4 holds ``/tmp/px4_lock-N`` (a stale file left by a killed one is free)."""
    path = Path(f"/tmp/px4_lock-{instance}")
    if not path.exists():
        return True
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    finally:
        os.close(fd)  # closing releases the probe's lock
    return True


def instance_free(kind: str, instance: int) -> bool:
    """Whether instance ``instance`` of ``kind`` could start now (its ports and lock free)."""
    if kind == ARDUCOPTER:
        base = 5760 + 10 * instance
        return all(_port_free(p, socket.SOCK_STREAM) for p in (base, base + 2, base + 3))
    udp = (14540 + instance, 14580 + instance, 18570 + instance, 19450 + instance,
           14280 + instance, 13030 + instance)
    return _px4_lock_free(instance) and all(_port_free(p, socket.SOCK_DGRAM) for p in udp)


def _lock(path: Path) -> int | None:
    """A descriptor holding an exclusive flock on ``path``, or None when another holds it."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _try_claim(kind: str, count: int, locks: Path) -> InstanceClaim | None:
    """``count`` instances locked and free now, or None (then none stays locked)."""
    limit = PX4_MAX_INSTANCES if kind == PX4 else ARDUCOPTER_MAX_INSTANCES
    held: dict[int, int] = {}
    for instance in range(limit):
        if len(held) == count:
            break
        fd = _lock(locks / f"{kind}-{instance}.lock")
        if fd is None:
            continue
        if instance_free(kind, instance):
            held[instance] = fd
        else:
            os.close(fd)
    claim = InstanceClaim(kind, held)
    if len(held) < count:
        claim.release()
        return None
    return claim


def claim_instances(kind: str, count: int, locks: Path = INSTANCE_LOCKS,
                    wait: float = 0.0) -> InstanceClaim:
    """Claim ``count`` instance numbers of ``kind``, lowest free first: each one locked in
    ``locks`` (no other claim holds it) and free now (:func:`instance_free`). All or
    none: while there are not enough, nothing is held, and the claim is tried again
    every ``INSTANCE_RETRY`` s for ``wait`` s.

    Raises ``OSError`` when there are still not enough (PX4 has ten: 0-9).
    """
    if kind not in KINDS:
        raise ValueError(f"unknown firmware {kind!r}; known: {', '.join(KINDS)}")
    limit = PX4_MAX_INSTANCES if kind == PX4 else ARDUCOPTER_MAX_INSTANCES
    locks.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + wait
    while True:
        claim = _try_claim(kind, count, locks)
        if claim is not None:
            return claim
        if count > limit or time.monotonic() >= deadline:
            raise OSError(f"no {count} free {kind} instance numbers of {limit} "
                          f"(waited {wait:g} s): other firmware runs on this machine")
        time.sleep(INSTANCE_RETRY)


def _arducopter_argv(binary: Path, instance: int, sysid: int, home: Home, speedup: float,
                     defaults: list[Path]) -> list[str]:
    argv = [str(binary), "--model", "+", "--speedup", f"{speedup:g}", "-I", str(instance),
            "--sysid", str(sysid), "--serial0", "tcp:0",
            "--home", f"{home.lat:.7f},{home.lon:.7f},{home.alt:.2f},{home.heading:g}"]
    if defaults:
        argv += ["--defaults", ",".join(str(p) for p in defaults)]
    return argv


def px4_command_links(binary: Path, folder: Path) -> Path:
    """A folder of ``px4-<module>`` links to ``binary``, one per link name beside it."""
    links = folder / "px4-commands"
    links.mkdir(parents=True, exist_ok=True)
    for name in sorted(p.name for p in binary.parent.glob("px4-*")):
        link = links / name
        if not link.is_symlink():
            link.symlink_to(binary)
    return links


def _start_one(kind: str, binary: Path, instance: int, sysid: int | None, home: Home,
               workdir: Path, speedup: float, params: dict[str, float],
               links: Path | None) -> FirmwareVehicle:
    workdir.mkdir(parents=True, exist_ok=True)
    log_path = workdir / "console.log"
    if kind == ARDUCOPTER:
        sysid = sysid or instance + 1
        defaults = [p for p in (binary.parent / "copter.parm",) if p.is_file()]
        if params:
            defaults.append(workdir / "extra.parm")
            defaults[-1].write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
        argv = _arducopter_argv(binary, instance, sysid, home, speedup, defaults)
        child = Child(f"arducopter-{instance}", argv, log_path=log_path, cwd=workdir)
        base = 5760 + 10 * instance
        return FirmwareVehicle(kind, instance, sysid, home, workdir,
                               f"tcp:127.0.0.1:{base}", f"tcp:127.0.0.1:{base + 2}", child)
    if sysid not in (None, instance + 1):
        raise ValueError(f"PX4 instance {instance} has MAV_SYS_ID {instance + 1}, not {sysid}")
    env = {**PX4_ENV, "PATH": f"{links}{os.pathsep}{os.environ.get('PATH', '')}",
           "PX4_HOME_LAT": f"{home.lat:.7f}", "PX4_HOME_LON": f"{home.lon:.7f}",
           "PX4_HOME_ALT": f"{home.alt:.2f}", "PX4_SIM_SPEED_FACTOR": f"{speedup:g}",
           "PX4_PARAM_SDLOG_MODE": "-1"}
    env.update({f"PX4_PARAM_{k}": f"{v:g}" for k, v in params.items()})
    argv = [str(binary), "-d", str(binary.parent.parent / "etc"), "-i", str(instance),
            "-w", str(workdir)]
    child = Child(f"px4-{instance}", argv, log_path=log_path, env=env, cwd=workdir)
    return FirmwareVehicle(kind, instance, instance + 1, home, workdir,
                           f"udpin:127.0.0.1:{14540 + instance}",
                           f"udpout:127.0.0.1:{18570 + instance}", child)


def instance_wait() -> float:
    """The ``SWARM_BRIDGE_INSTANCE_WAIT`` variable (s, finite, >= 0; 0 when unset).

    Raises ``ValueError`` naming the variable for any other value.
    """
    text = os.environ.get(INSTANCE_WAIT_ENV, "0")
    try:
        wait = float(text)
    except ValueError:
        wait = math.nan
    if not 0.0 <= wait < math.inf:
        raise ValueError(f"{INSTANCE_WAIT_ENV}={text!r}: expected a number of seconds >= 0")
    return wait


def start_firmware(kind: str, homes: Sequence[Home], folder: str | os.PathLike[str], *,
                   binary: str | os.PathLike[str] | None = None,
                   sysids: Sequence[int] | None = None, speedup: float = 1.0,
                   params: dict[str, float] | None = None) -> FirmwareFleet:
    """Start one ``kind`` firmware process per home; return them as a :class:`FirmwareFleet`.

    Parameters
    ----------
    kind:
        ``arducopter`` or ``px4``.
    homes:
        Each vehicle's :class:`Home` (deg, deg, m AMSL).
    folder:
        Working directories ``<folder>/<kind>-<instance>`` are made here (a reused one
        keeps the firmware's stored parameters from its last run).
    binary:
        The firmware executable (default: :func:`firmware_binary`).
    sysids:
        ArduCopter sysids (default ``instance + 1``); PX4's is always ``instance + 1``.
    speedup:
        Simulation speed factor (1 = real time).
    params:
        Parameters set at boot (ArduCopter: an extra defaults file; PX4:
        ``PX4_PARAM_<NAME>``).

    Raises
    ------
    FirmwareMissingError, OSError
        Without the binary, or without enough free instance numbers (after waiting
        ``SWARM_BRIDGE_INSTANCE_WAIT`` s for them, 0 unless set). Processes already
        started are stopped, and the numbers given back, before the error propagates.
    """
    path = firmware_binary(kind, binary)
    if sysids is not None and len(sysids) != len(homes):
        raise ValueError(f"{len(sysids)} sysids for {len(homes)} homes")
    claim = claim_instances(kind, len(homes), wait=instance_wait())
    fleet = FirmwareFleet(kind, claim=claim)
    try:
        root = Path(folder).resolve()
        links = px4_command_links(path, root) if kind == PX4 else None
        for n, (instance, home) in enumerate(zip(claim.instances, homes, strict=True)):
            fleet.vehicles.append(_start_one(
                kind, path, instance, None if sysids is None else sysids[n], home,
                root / f"{kind}-{instance}", speedup, dict(params or {}), links))
    except BaseException:
        fleet.stop()
        raise
    return fleet


@contextlib.contextmanager
def running_firmware(kind: str, homes: Sequence[Home], folder: str | os.PathLike[str],
                     **kw: object) -> Iterator[FirmwareFleet]:
    """:func:`start_firmware` as a context: the processes are stopped on exit."""
    fleet = start_firmware(kind, homes, folder, **kw)  # type: ignore[arg-type]
    try:
        yield fleet
    finally:
        fleet.stop()
