"""Child processes of a SITL run: started in their own process group, always reaped.

Every child gets SIGTERM first, then SIGKILL after a grace period, so a run leaves no
orphans whether it ends normally, on Ctrl-C, or because one part crashed. On Linux each
child also asks the kernel for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``),
so a parent killed outright (SIGTERM without a handler, SIGKILL) takes its children with
it. The kernel counts the *thread* that started the child as its parent: start children
from a thread that lives as long as they should (the main thread).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path

TAIL_LINES = 40
"""Lines of a child's output kept for error messages."""
DUMP_WAIT = 0.5
"""s a child that did not stop in its grace period gets to write its tracebacks (on the
dump signal of :meth:`Child.stop`) before SIGKILL."""


PR_SET_PDEATHSIG = 1
"""prctl option (linux/prctl.h): the signal a process gets when its parent dies."""


def _pdeathsig_setter() -> Callable[..., int] | None:
    """libc's prctl, resolved before any fork (None off Linux or without libc)."""
    if sys.platform != "linux":
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None
    return libc.prctl


_PRCTL = _pdeathsig_setter()


def die_with_parent(parent: int) -> None:
    """In a forked child before exec: SIGTERM this process when its parent dies, and at
    once if ``parent`` (the pid that forked it) is already gone."""
    if _PRCTL is None:
        return
    _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)


class ChildFailedError(RuntimeError):
    """A child process exited or did not become ready; the message carries its output tail."""


class Child:
    """One child process whose combined output is drained by a thread (kept as a tail and
    optionally written to a log file)."""

    def __init__(self, name: str, argv: Sequence[str], log_path: Path | None = None,
                 env: dict[str, str] | None = None, cwd: Path | None = None) -> None:
        self.name = name
        self.argv = list(argv)
        self.tail: deque[str] = deque(maxlen=TAIL_LINES)
        self._ready_lines: deque[str] = deque()
        self._ready = threading.Condition()
        self._log = open(log_path, "w") if log_path is not None else None  # noqa: SIM115
        self.proc = subprocess.Popen(
            self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1, start_new_session=True,
            env={**os.environ, **(env or {})}, cwd=cwd,
            preexec_fn=functools.partial(die_with_parent, os.getpid()),
        )
        self._reader = threading.Thread(target=self._drain, name=f"{name}-output", daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.tail.append(line.rstrip())
            if self._log is not None:
                self._log.write(line)
                self._log.flush()
            with self._ready:
                self._ready_lines.append(line)
                self._ready.notify_all()
        with self._ready:
            self._ready.notify_all()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def wait_for_line(self, prefix: str, timeout: float) -> str:
        """Block until the child prints a line starting with ``prefix``.

        Raises :class:`ChildFailedError` if it exits first or the timeout (s) passes.
        """
        deadline = time.monotonic() + timeout
        with self._ready:
            while True:
                while self._ready_lines:
                    line = self._ready_lines.popleft()
                    if line.startswith(prefix):
                        return line.rstrip()
                if not self.running() and not self._reader.is_alive():
                    code = self.proc.returncode
                    raise ChildFailedError(self.describe(f"exited with code {code}"))
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ChildFailedError(self.describe(f"printed no '{prefix}' in {timeout:g} s"))
                self._ready.wait(min(left, 0.2))

    def describe(self, what: str) -> str:
        tail = "\n".join(f"    {line}" for line in self.tail)
        return f"{self.name} {what}; last output:\n{tail}" if tail else f"{self.name} {what}"

    def stop(self, grace: float = 10.0, dump: signal.Signals | None = None) -> int | None:
        """SIGTERM the child's process group, SIGKILL it after ``grace`` seconds; reap it.
        A child still running at the deadline first gets ``dump`` (if given: a signal on
        which it writes its threads' tracebacks to its log) and :data:`DUMP_WAIT` s."""
        if self.running():
            _signal_group(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                if dump is not None:
                    with contextlib.suppress(ProcessLookupError, PermissionError):
                        os.kill(self.proc.pid, dump)
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        self.proc.wait(timeout=DUMP_WAIT)
                _signal_group(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5.0)
        else:
            # The leader is gone; make sure nothing it started lingers.
            _signal_group(self.proc.pid, signal.SIGKILL)
        self._reader.join(timeout=2.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.returncode


def stop_all(children: Sequence[Child], grace: float,
             dump: signal.Signals | None = None) -> None:
    """SIGTERM every child at once, SIGKILL those still running ``grace`` s later (after
    ``dump``, as :meth:`Child.stop`); reap all.

    Children that take their time to stop (agents leaving their vehicles in a safe mode)
    then stop in parallel instead of one after the other.
    """
    for child in children:
        if child.running():
            _signal_group(child.proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for child in children:
        child.stop(grace=max(deadline - time.monotonic(), 0.0), dump=dump)


def _signal_group(pid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, sig)


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time (s) used so far by process ``pid`` (Linux /proc), or None."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks
