"""The child processes of a multi-process benchmark: each prints one JSON line of results."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Sequence
from typing import Any


def results_of(procs: Sequence[subprocess.Popen], timeout: float = 30.0) -> list[dict[str, Any]]:
    """The JSON line each of ``procs`` prints (stdout a pipe), then each one's exit,
    waited for at most ``timeout`` s."""
    results = [json.loads(proc.stdout.readline()) for proc in procs]  # type: ignore[union-attr]
    for proc in procs:
        proc.wait(timeout=timeout)
    return results


def kill_left(procs: Sequence[subprocess.Popen]) -> None:
    """Kill and reap the ones of ``procs`` still running (after a failure or a timeout)."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
