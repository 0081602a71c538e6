"""``bench soak``: its process probes, sampling schedule, summary and samples.csv, and a
short soak of three vehicles run as a user would."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from share_util import subprocess_env, swarm_bridge_cmd

from swarm_bridge.bench.soak_samples import (
    MB,
    ORCHESTRATOR,
    ProcessSample,
    Sample,
    SampleCsv,
    Sampler,
    probe_processes,
    process_kind,
    rss_bytes,
    summarise,
)


def sample(t: float, processes: list[ProcessSample], *, ticks: int = 0, late: int = 0,
           missed: int = 0, dropped: int = 0, received: int = 0, rejected: int = 0,
           members: int = 3, load: float = 1.0, flocking: int = 3,
           airborne: int = 3) -> Sample:
    return Sample(t=t, unix_time=1.8e9 + t, load=(load, load, load), processes=tuple(processes),
                  members=members, airborne=airborne,
                  phases={"FLOCKING": flocking, "PILOT": members - flocking},
                  ticks=ticks, late_ticks=late, missed_ticks=missed,
                  neighbours_dropped=dropped, states_received=received,
                  states_rejected=rejected)


def test_this_process_has_memory_and_cpu_and_a_gone_one_is_left_out() -> None:
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    probed = probe_processes([(ORCHESTRATOR, os.getpid()), ("worker 0", gone.pid)])
    assert [p.name for p in probed] == [ORCHESTRATOR]
    assert probed[0].rss_bytes > 1 * MB
    assert probed[0].cpu_s > 0.0
    assert rss_bytes(gone.pid) is None


def test_process_kinds_group_by_the_first_word_of_the_run_name() -> None:
    assert process_kind("worker 1") == "worker"
    assert process_kind("vehicle-sim (ardupilot)") == "vehicle-sim"
    assert process_kind(ORCHESTRATOR) == ORCHESTRATOR


def test_the_sampler_samples_at_each_interval_and_when_the_flight_ends() -> None:
    seen: list[Any] = []
    sampler = Sampler(10.0, seen.append, probe=lambda view: view.elapsed)
    for elapsed in (0.0, 0.5, 9.9, 10.2, 15.0, 31.0, 33.0):
        sampler(SimpleNamespace(elapsed=elapsed, final=False))
    sampler(SimpleNamespace(elapsed=35.0, final=True))
    # due at 0, 10, 20 (taken late at 31, so 30 is skipped), 40; and the end
    assert seen == [0.0, 10.2, 31.0, 35.0]
    assert sampler.samples == seen
    with pytest.raises(ValueError, match="interval"):
        Sampler(0.0, seen.append)


def test_the_summary_gives_memory_growth_cpu_on_time_and_drops() -> None:
    hours = [0.0, 0.25, 0.5, 0.75, 1.0]
    worker_growth, sim_rss = 12.0, 80.0  # MB per hour, MB
    samples = []
    for k, h in enumerate(hours):
        t = 3600.0 * h
        processes = [
            ProcessSample(ORCHESTRATOR, 1, int(200 * MB), 0.1 * t),
            ProcessSample("vehicle-sim (ardupilot)", 2, int(sim_rss * MB), 0.2 * t),
            ProcessSample("worker 0", 3, int((100 + worker_growth * h) * MB), 0.5 * t),
            ProcessSample("worker 1", 4, int((100 + worker_growth * h) * MB), 0.5 * t),
        ]
        # 1000 ticks per interval; the third interval has 40 late and 10 missed
        late = 40 * (k >= 3)
        missed = 10 * (k >= 3)
        samples.append(sample(t, processes, ticks=500 + 1000 * k, late=late, missed=missed,
                              dropped=2 * k, received=10000 * k, rejected=k, load=1.0 + k,
                              flocking=0 if k == 0 else 3 - (k == 4),
                              airborne=3 - (k == 4)))
    summary = summarise(samples)
    rows = {r["kind"]: r for r in summary["processes"]}
    assert list(rows) == [ORCHESTRATOR, "vehicle-sim", "worker"]
    worker = rows["worker"]
    assert worker["processes"] == 2
    assert worker["rss_start_mb"] == pytest.approx(200.0, abs=0.01)
    assert worker["rss_end_mb"] == pytest.approx(200.0 + 2 * worker_growth, abs=0.01)
    assert worker["rss_growth_mb_per_h"] == pytest.approx(2 * worker_growth, abs=0.01)
    assert worker["cpu_percent_of_core"] == pytest.approx(100.0)
    assert rows["vehicle-sim"]["rss_growth_mb_per_h"] == pytest.approx(0.0, abs=1e-6)
    assert rows["vehicle-sim"]["cpu_percent_of_core"] == pytest.approx(20.0)
    assert all(r["alive_to_end"] for r in rows.values())
    assert summary["ticks"] == 4000
    assert summary["on_time_fraction"] == pytest.approx(1 - 50 / 4010)
    assert summary["on_time_worst_interval"] == pytest.approx(1 - 50 / 1010)
    assert summary["neighbours_dropped"] == 8
    assert summary["states_rejected"] == 4
    assert summary["states_received"] == 40000
    assert summary["load1_max"] == pytest.approx(5.0)
    assert summary["duration_s"] == pytest.approx(3600.0)
    # none flocking yet at the first sample (start just sent); one vehicle lost at the end:
    # no longer airborne, its agent handed over to a pilot
    assert (summary["airborne_min"], summary["airborne_end"], summary["flocking_min"]) == (
        2, 2, 2)
    assert summary["phases_end"] == {"FLOCKING": 2, "PILOT": 1}


def test_a_process_that_died_is_flagged_and_a_single_sample_has_no_rates() -> None:
    alive = ProcessSample("worker 0", 3, 100 * MB, 1.0)
    samples = [sample(0.0, [alive]), sample(60.0, [])]
    row = summarise(samples)["processes"][0]
    assert row["alive_to_end"] is False
    single = summarise(samples[:1])
    assert single["processes"][0]["rss_growth_mb_per_h"] is None
    assert single["processes"][0]["cpu_percent_of_core"] is None
    assert single["on_time_fraction"] is None
    with pytest.raises(ValueError, match="no samples"):
        summarise([])


def test_samples_csv_has_a_row_per_sample_and_blanks_a_gone_process(tmp_path: Path) -> None:
    path = tmp_path / "samples.csv"
    writer = SampleCsv(path)
    a = ProcessSample("worker 0", 3, 100 * MB, 1.5)
    b = ProcessSample("vehicle-sim (px4)", 2, 50 * MB, 2.5)
    writer.write(sample(0.0, [a, b], ticks=10))
    writer.write(sample(60.0, [b], ticks=20))
    writer.close()
    rows = list(csv.DictReader(path.open()))
    assert [r["ticks"] for r in rows] == ["10", "20"]
    assert [r["flocking"] for r in rows] == ["3", "3"]
    assert float(rows[0]["rss_mb:worker 0"]) == pytest.approx(100.0)
    assert rows[1]["rss_mb:worker 0"] == ""
    assert float(rows[1]["cpu_s:vehicle-sim (px4)"]) == pytest.approx(2.5)


@pytest.mark.protocol
def test_a_short_soak_samples_every_process_and_writes_its_files(tmp_path: Path,
                                                                 configs_dir: Path) -> None:
    out = tmp_path / "soak"
    proc = subprocess.run(
        swarm_bridge_cmd("bench", "soak", "--config", str(configs_dir / "aggregation.toml"),
                         "--n", "3", "--duration", "15", "--sample-interval", "3",
                         "--workers", "1", "--out", str(out)),
        env=subprocess_env(), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "soak.json").read_text())
    assert result["error"] is None
    samples = result["samples"]
    assert len(samples) >= 3  # the first, at least one due, and the end of the flight
    assert samples[-1]["t"] >= 15.0
    kinds = {process_kind(p["name"]) for s in samples for p in s["processes"]}
    assert kinds == {ORCHESTRATOR, "vehicle-sim", "worker"}
    assert all(p["rss_bytes"] > 0 for s in samples for p in s["processes"])
    assert samples[-1]["ticks"] > samples[0]["ticks"]
    assert all(s["members"] == 3 for s in samples)
    assert samples[-1]["phases"] == {"FLOCKING": 3}
    assert samples[-1]["airborne"] == 3
    summary = result["summary"]
    assert summary["samples"] == len(samples)
    assert summary["ticks"] == samples[-1]["ticks"] - samples[0]["ticks"]
    assert summary["states_received"] > 0
    assert [r["kind"] for r in summary["processes"]] == [ORCHESTRATOR, "vehicle-sim", "worker"]
    assert all(r["alive_to_end"] for r in summary["processes"])
    with (out / "samples.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == len(samples)
    assert (out / "sitl" / "trajectory.csv").is_file()
    assert "RSS growth" in proc.stdout and "control ticks on time" in proc.stdout
