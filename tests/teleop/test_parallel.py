"""Parallel case runners: the results do not depend on how many processes, or which cluster, ran them."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest

from detection.datasets.generate import _generate_job
from teleop.core.errors import UserError
from teleop.core.parallel import available_cores, check_jobs, map_cases

#: two of the quick suite's cases (about 0.15 s each)
CASES = [("quick", 0), ("quick", 1)]


def _case_fields(case: Any) -> tuple[Any, ...]:
    return (case.name, case.split, case.seed, case.contact_time_s, case.sample_rate_hz, case.noise_sigma_n,
            case.sensor, dict(case.tags), case.t_s.tobytes(), case.force_n.tobytes())


@pytest.fixture(scope="module")
def serial_cases() -> list[Any]:
    return map_cases(_generate_job, CASES, jobs=1)


def test_default_jobs_are_the_cores_this_process_may_use() -> None:
    assert available_cores() == len(os.sched_getaffinity(0))
    assert check_jobs(None) == available_cores()
    assert check_jobs(3) == 3
    with pytest.raises(UserError, match="--jobs 0"):
        check_jobs(0)


def test_two_processes_give_bit_identical_cases(serial_cases: list[Any]) -> None:
    done: list[int] = []
    parallel = map_cases(_generate_job, CASES, jobs=2, progress=lambda n, total, i, r: done.append(i))
    assert sorted(done) == [0, 1]
    assert [_case_fields(c) for c in parallel] == [_case_fields(c) for c in serial_cases]


def test_a_dask_cluster_gives_the_same_cases(serial_cases: list[Any]) -> None:
    distributed = pytest.importorskip("distributed")
    # loopback only, threads in this process: no ports beyond 127.0.0.1, nothing left running
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        on_cluster = map_cases(_generate_job, CASES, scheduler=client)
        # an address works as well as a client (what --scheduler tcp://HOST:PORT passes)
        by_address = map_cases(_generate_job, CASES[:1], scheduler=cluster.scheduler_address)
    assert [_case_fields(c) for c in on_cluster] == [_case_fields(c) for c in serial_cases]
    assert _case_fields(by_address[0]) == _case_fields(serial_cases[0])
    assert np.array_equal(on_cluster[1].force_n, serial_cases[1].force_n)


def test_a_scheduler_that_is_not_an_address_is_one_line() -> None:
    with pytest.raises(UserError, match="expected tcp://HOST:PORT"):
        map_cases(_generate_job, CASES, scheduler="localhost:8786")


def _simulate_json(capsys: pytest.CaptureFixture[str], *extra: str) -> dict[str, Any]:
    import json

    from teleop.cli import main

    assert main(["simulate", "--experiment", "4.5", "--speed-mm-s", "paper,9", "--json", *extra]) == 0
    doc: dict[str, Any] = json.loads(capsys.readouterr().out)
    return doc


def test_simulate_on_a_dask_cluster_equals_the_local_run(capsys: pytest.CaptureFixture[str]) -> None:
    distributed = pytest.importorskip("distributed")
    local = _simulate_json(capsys, "--jobs", "1")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = _simulate_json(capsys, "--scheduler", cluster.scheduler_address)
    assert len(local["runs"]) == 2
    assert remote["runs"] == local["runs"]
    assert remote["summary"] == local["summary"]


def test_a_campaign_is_reproducible_and_independent_of_the_job_count(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from teleop.cli import main
    from teleop.studies.campaign import CampaignSpec, draw

    assert draw(CampaignSpec(runs=50, campaign_seed=3)) == draw(CampaignSpec(runs=50, campaign_seed=3))
    assert draw(CampaignSpec(runs=50, campaign_seed=3)) != draw(CampaignSpec(runs=50, campaign_seed=4))
    runs = {}
    for jobs in ("1", "2"):
        assert main(["campaign", "--runs", "1000", "--sample", "2", "--json", "--jobs", jobs]) == 0
        doc = json.loads(capsys.readouterr().out)
        runs[jobs] = [{k: v for k, v in r.items() if k != "cpu_s"} for r in doc["runs"]]
        assert doc["estimate"]["runs"] == 1000 and doc["estimate"]["this_machine_wall_s"] > 0
    assert runs["1"] == runs["2"]
    assert [r["index"] for r in runs["1"]] == [0, 1]


def test_a_campaign_with_a_bad_range_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from teleop.cli import main

    assert main(["campaign", "--speed-mm-s", "9,1", "--sample", "1"]) == 2
    assert "speed_mm_s_min/max" in capsys.readouterr().err


def test_experiment_seeds_in_two_processes_equal_one() -> None:
    from sim_plant.experiments import PAPER_EXPERIMENTS
    from sim_plant.report import run_experiments

    presets = [PAPER_EXPERIMENTS["4.5"], PAPER_EXPERIMENTS["1.1"]]
    written: list[tuple[str, int]] = []
    serial = run_experiments(presets, seeds=2, jobs=1)
    parallel = run_experiments(presets, seeds=2, jobs=2, keep=True,
                               on_record=lambda p, seed, rec: written.append((p.id, seed)))
    assert [r.to_json_dict() for r in parallel] == [r.to_json_dict() for r in serial]
    assert sorted(written) == [("1.1", 0), ("1.1", 1), ("4.5", 0), ("4.5", 1)]
    assert all(s.record is None for r in serial for s in r.seeds)  # not kept unless asked
    assert all(s.record is not None for r in parallel for s in r.seeds)


def test_a_campaign_draws_the_start_and_the_noise_level_and_runs_them() -> None:
    import math

    from teleop.studies.campaign import CampaignSpec, draw, run_case, summarise

    spec = CampaignSpec(runs=400, campaign_seed=5, gap_mm_min=2.0, gap_mm_max=15.0, added_noise_n_max=0.03)
    cases = draw(spec)
    gaps = [c[7] for c in cases]
    paper = sum(1 for g in gaps if g is None)
    assert 60 <= paper <= 140  # 25 % of 400 paper-protocol starts, the rest approaches from a gap
    assert all(2.0 <= g <= 15.0 for g in gaps if g is not None)
    noise = [c[8] for c in cases]
    assert all(0.0 <= n <= 0.03 for n in noise) and max(noise) > 0.02
    # the fields drawn before the start and the noise were added are unchanged by them
    old = draw(CampaignSpec(runs=400, campaign_seed=5))
    assert [c[:7] for c in cases] == [c[:7] for c in old]
    # an approach from a gap, with noise: what the session ran is what was drawn
    case = next(c for c in cases if c[7] is not None and c[7] < 6.0 and c[8] > 0.01)
    r = run_case(case)
    assert r["gap_mm"] == case[7] and r["added_noise_n"] == case[8]
    assert r["contact_time_s"] is not None and r["detected"] and r["invariant_violations"] == 0
    s = summarise([r])
    assert s["over_10n"] == 0 and s["p95_peak_contact_force_n"] == r["peak_contact_force_n"]
    assert math.isfinite(s["p95_travel_after_contact_mm"])


def test_added_noise_reaches_the_rig_and_the_slave_in_quadrature() -> None:
    import math

    from sim_plant.experiments import PAPER_EXPERIMENTS, rig_params_for
    from teleop.slave.config import SlaveConfig
    from teleop.studies.lockstep import with_added_noise

    params = rig_params_for(PAPER_EXPERIMENTS["4.5"], rig="ideal")
    cfg, noisy = with_added_noise(SlaveConfig(), params, 0.02)
    assert noisy.sensor.noise_std_n == math.hypot(params.sensor.noise_std_n, 0.02)
    assert cfg.sensor_noise_n == math.hypot(SlaveConfig().sensor_noise_n, 0.02)
    assert noisy.contact == params.contact and noisy.tissue == params.tissue


def test_a_campaign_with_a_bad_gap_range_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from teleop.cli import main

    assert main(["campaign", "--gap-mm", "9", "--sample", "1"]) == 2
    assert "--gap-mm 9: expected MIN,MAX in mm" in capsys.readouterr().err
    assert main(["campaign", "--gap-mm", "0,5", "--sample", "1"]) == 2
    assert "gap_mm_min/max" in capsys.readouterr().err
    # from behind the slave's soft limit (30 mm) no run would ever enable
    assert main(["campaign", "--gap-mm", "1,40", "--sample", "1"]) == 2
    assert "soft limit" in capsys.readouterr().err
    assert main(["campaign", "--added-noise-n", "-1", "--sample", "1"]) == 2
    assert "added_noise_n_max" in capsys.readouterr().err
