"""Monte Carlo over closed-loop trials: executors (process pool, threads, Dask), summaries, CLI."""

import contextlib
import json
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.loop.config import ClosedLoopConfig, HandlingProcedure
from ranger_est.loop.engines import run_trial
from ranger_est.loop.monte_carlo import compare, run_study, summarize, wilson_interval
from ranger_est.reports.closed_loop import write_comparison

CONFIG = ClosedLoopConfig(balance_s=2.5, procedure=HandlingProcedure(calibration_s=0.2))
PAIRS = [("truth", "lqr"), ("legacy", "lqr"), ("truth", "standby")]


def _outcomes(results):
    """Every trial's scalar outcome, NaN written as a string so that equal means identical."""
    return {pair: [{k: "nan" if isinstance(v, float) and math.isnan(v) else v
                    for k, v in r.summary().items()} for r in trials]
            for pair, trials in results.items()}


@pytest.fixture(scope="module")
def in_process():
    return run_study(CONFIG, PAIRS, seed=5, trials=3, workers=1)


def test_results_in_trial_order_and_equal_to_single_trials(in_process):
    for (est, ctrl), trials in in_process.items():
        assert [r.trial for r in trials] == [0, 1, 2]
        direct = run_trial(CONFIG, est, ctrl, 5, 2)
        assert _outcomes({0: [trials[2]]}) == _outcomes({0: [direct]})


def test_default_process_pool_gives_the_same_numbers(in_process):
    pooled = run_study(CONFIG, PAIRS, seed=5, trials=3, workers=2)
    assert _outcomes(pooled) == _outcomes(in_process)


def test_any_executor_gives_the_same_numbers(in_process):
    with ThreadPoolExecutor(max_workers=3) as pool:
        threaded = run_study(CONFIG, PAIRS, seed=5, trials=3, executor=pool)
    assert _outcomes(threaded) == _outcomes(in_process)


@pytest.fixture(scope="module")
def dask_cluster():
    # distributed is in the test extra: a missing install fails here instead of skipping.
    import distributed

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        yield cluster


def test_dask_local_cluster_executor(in_process, dask_cluster):
    import distributed

    with distributed.Client(dask_cluster) as client:
        results = run_study(CONFIG, PAIRS, seed=5, trials=3, executor=client.get_executor())
    assert _outcomes(results) == _outcomes(in_process)


def test_cli_runs_the_trials_on_a_dask_scheduler(dask_cluster, capsys):
    argv = ["balance", "--estimator", "truth", "--controller", "lqr", "--trials", "2",
            "--seconds", "2.5", "--seed", "5", "--json"]
    assert main(argv + ["--workers", "1"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert main(argv + ["--scheduler", dask_cluster.scheduler_address]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert remote == local and remote["trials"] == 2


def test_cli_scheduler_errors(capsys):
    assert main(["balance", "--estimator", "truth", "--trials", "1", "--scheduler", "tcp://127.0.0.1:9",
                 "--workers", "2"]) == 2
    assert "--scheduler and --workers" in capsys.readouterr().err
    assert main(["balance", "--estimator", "truth", "--trials", "1", "--seconds", "1",
                 "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "1"]) == 2
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err and len(err.splitlines()) == 1


def test_summary_pools_trials(in_process):
    standby = summarize(in_process[("truth", "standby")])
    assert standby.balanced_fraction == 0.0 and len(standby.fall_times_s) == 3
    assert standby.median_time_to_fall_s == pytest.approx(np.median(standby.fall_times_s))
    assert standby.torque_rms_nm == 0.0
    oracle = summarize(in_process[("truth", "lqr")])
    assert oracle.balanced_fraction == 1.0 and oracle.median_time_to_fall_s is None
    ticks = np.array([r.balance_ticks for r in in_process[("truth", "lqr")]])
    rms = np.array([r.torque_rms_nm for r in in_process[("truth", "lqr")]])
    assert oracle.torque_rms_nm == pytest.approx(math.sqrt(np.sum(ticks * rms**2) / ticks.sum()))


def test_wilson_interval_against_the_closed_form():
    lo, hi = wilson_interval(19, 20)
    assert (lo, hi) == pytest.approx((0.7639, 0.9911), abs=1e-4)  # the textbook values for 19/20
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_bad_study_arguments():
    with pytest.raises(ValueError, match="trials"):
        run_study(CONFIG, PAIRS, seed=0, trials=0)
    with pytest.raises(ValueError, match="twice"):
        run_study(CONFIG, PAIRS + PAIRS[:1], seed=0, trials=1)
    with pytest.raises(ValueError, match="seed"):
        run_study(CONFIG, PAIRS, seed=-1, trials=1)


def test_comparison_outputs_are_complete_deterministic_and_not_overwritten(tmp_path):
    config = replace(CONFIG, balance_s=0.5)  # standby does not fall yet: legacy + lqr wins on torque
    comparison = compare(config, ["truth", "legacy"], ["standby", "lqr"], seed=1, trials=2, workers=1)
    first = write_comparison(tmp_path / "a", comparison)
    second = write_comparison(tmp_path / "b", comparison)
    assert sorted(first) == sorted(second) == sorted(
        ["compare.md", "compare.json", "typical_trial_lqr.png", "typical_trial_best.png",
         "time_to_fall.png", "best_trial.mcap"])
    for name in first:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    doc = json.loads((tmp_path / "a" / "compare.json").read_text())
    assert len(doc["results"]) == 4 and doc["best_pair"]["estimator"] == "legacy"
    with pytest.raises(ValueError, match="exists"):
        write_comparison(tmp_path / "a", comparison)
    from ranger_est.datasets.dataset import read_dataset

    log = read_dataset(tmp_path / "a" / "best_trial.mcap")
    assert log.metadata.scenario == "balance-closed-loop" and len(log.frames) == len(log.truth)


def test_cli_json_document(capsys):
    code = main(["balance", "--estimator", "truth", "--controller", "standby", "--trials", "2",
                 "--seconds", "3", "--workers", "1", "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("estimator", "controller", "trials", "balanced_fraction", "median_time_to_fall_s",
                "torque_rms_nm", "theta_error_rms_rad"):
        assert key in doc
    assert doc["trials"] == 2 and doc["balanced_fraction"] == 0.0
    assert doc["median_time_to_fall_s"] == pytest.approx(np.median(doc["fall_times_s"]))


def test_cli_null_median_when_none_fell(capsys):
    assert main(["balance", "--estimator", "truth", "--trials", "1", "--seconds", "1",
                 "--workers", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["median_time_to_fall_s"] is None


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["balance"], "--estimator"),
        (["balance", "--estimator", "nope"], "unknown estimator"),
        (["balance", "--estimator", "truth", "--controller", "nope"], "unknown controller"),
        (["balance", "--estimator", "truth", "--seconds", "-1"], "--seconds"),
        (["balance", "--compare"], "--out"),
        (["balance", "--estimator", "ekf", "--estimator-options", "{bad"], "JSON"),
    ],
)
def test_cli_bad_input_is_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("executor", [None, "threads"])
def test_studies_on_one_pool_equal_each_study_alone_and_report_each_when_done(executor):
    from ranger_est.loop.monte_carlo import run_studies

    short = replace(CONFIG, balance_s=0.5)
    studies = [(short, [("truth", "lqr"), ("legacy", "lqr")]), (short.robot_as_it_is(), [("truth", "robust")])]
    reported = []
    with ThreadPoolExecutor(2) if executor else contextlib.nullcontext() as pool:
        both = run_studies(studies, 3, 2, workers=1 if pool is None else None, executor=pool,
                           on_study_done=lambda i, r: reported.append((i, r)))
    assert [i for i, _ in reported] == [0, 1] and [r for _, r in reported] == both
    for (config, pairs), got in zip(studies, both, strict=True):
        alone = run_study(config, pairs, 3, 2, workers=1)
        assert {p: [r.summary() for r in rs] for p, rs in got.items()} == \
            {p: [r.summary() for r in rs] for p, rs in alone.items()}
