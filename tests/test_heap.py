"""The heap thresholds for numpy's large temporaries (:mod:`swarm_bridge.heap`)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHURN = """
import resource, sys
import numpy as np
if sys.argv[1] == "tuned":
    from swarm_bridge.heap import keep_freed_memory
    assert keep_freed_memory()
def churn():  # arrays of 80 KiB to 800 KiB made and freed, as the law's temporaries
    for _ in range(20):
        keep = [np.ones(n) for n in (10_000, 20_000, 50_000, 100_000, 20_000, 60_000)]
        for a in keep:
            b = a * 2.0
            del b
        del keep
churn()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
churn()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def page_faults(mode: str) -> int:
    """Minor page faults of the second round of the churn, in a fresh interpreter."""
    done = subprocess.run([sys.executable, "-c", CHURN, mode], capture_output=True, text=True,
                          timeout=120, check=True)
    return int(done.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_temporaries_are_reused_without_page_faults() -> None:
    plain, tuned = page_faults("plain"), page_faults("tuned")
    assert tuned < 50 < plain, (plain, tuned)
