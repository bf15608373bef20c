"""The report as a document: blocks of headings, paragraphs, tables and images.

A block is ``("h1" | "h2" | "h3", text)``, ``("p", text)``, ``("table", header, rows)`` or
``("img", file name, caption)``; :mod:`ranger_est.reports.render` turns a list of them into
Markdown and HTML. :func:`bench_document` lays out a benchmark's ``results.json`` document,
:func:`log_document` a log report's. Numbers are formatted to 3 significant digits, a missing
or non-finite one as a dash.
"""

from __future__ import annotations

import math

from .. import strict_json
from ..sensors.gyro_noise import PAPER_TABLE3, PAPER_TABLE4
from .consistency_section import consistency_blocks
from .report import LEGACY, BenchSettings
from .scoring import ANGLES, mark_key
from .summary import (
    FLAG,
    NEES_NOTE,
    ZERO_NOTE,
    flag_cell,
    headline_blocks,
    nees_verdict,
    zero_flagged,
)


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}g}"


def bench_document(results: dict, settings: BenchSettings) -> list:
    """The benchmark report's blocks, from its ``results.json`` document."""
    marks = settings.drift_marks_s
    b: list = [("h1", "ranger_est: drift and noise benchmark")]
    b.append(("p", (
        f"Every registered estimator on every standard dataset: {settings.trials} seeded trials of "
        f"{settings.trial_seconds:g} s per dataset (seeds {settings.seed} to "
        f"{settings.seed + settings.trials - 1}). Library version {results['library_version']}. "
        "Errors are estimate minus truth; times count from each estimate's start of integration."
    )))
    b.extend(headline_blocks(results))
    b.extend(_estimator_list(results))
    for name, d in results["datasets"].items():
        b.append(("h2", f"Dataset `{name}`"))
        b.append(("p", f"{d['summary']}; {d['provenance']['ticks_per_trial']} ticks per trial."))
        study = results.get("noise_study") if name == "rest-standby" else None
        b.extend(_dataset_blocks(name, d["estimators"], marks, settings, study))
    b.extend(_legacy_blocks(results.get("legacy_figures")))
    b.extend(_closed_loop_blocks(results["closed_loop"]))
    b.extend(_throughput_blocks(results["throughput"]))
    b.extend(_provenance_blocks(results))
    return b


def _estimator_list(results: dict) -> list:
    rows = [[f"`{n}`", s] for n, s in results["estimators"].items()]
    rows += [[f"`{n}`", "absent: not registered in this library"] for n in results["absent_estimators"]]
    return [("h2", "Estimators"), ("table", ["estimator", "summary"], rows)]


def _ok(est: dict) -> dict:
    return {n: s for n, s in est.items() if s["status"] == "ok"}


def _failed_blocks(est: dict) -> list:
    failed = [[f"`{n}`", s["message"]] for n, s in est.items() if s["status"] == "failed"]
    return [("p", "Estimators that could not run on this dataset:"), ("table", ["estimator", "error"], failed)] if failed else []


def _with_references(est: dict, rows_of, references: list) -> list:
    """Each estimator's rows, with the reference rows right after the legacy estimator's."""
    rows = []
    for name, s in _ok(est).items():
        rows.extend(rows_of(name, s))
        if name == LEGACY:
            rows.extend(references)
    if LEGACY not in _ok(est):
        rows.extend(references)
    return rows


def _zero_cell(value, scores: dict) -> str:
    """A figure, flagged when it is an exact 0 of an estimator that is not exact (.summary)."""
    return flag_cell(_fmt(value), zero_flagged(value, scores))


def _with_zero_note(table: tuple) -> list:
    """The table, and the note on flagged zeros when one of its cells is flagged."""
    flagged = any(FLAG in str(cell) for row in table[2] for cell in row)
    return [table, ("p", ZERO_NOTE)] if flagged else [table]


def _drift_table(est: dict, marks, references: list) -> tuple:
    header = ["estimator", "row"] + [f"|δ{'θ' if a == 'theta' else 'φ'}| {_mark_label(m)} (rad)" for m in marks for a in ANGLES]

    def rows_of(name, s):
        return [[f"`{name}`", label] + [_zero_cell(s["drift"][a][mark_key(m)][stat], s) for m in marks for a in ANGLES]
                for stat, label in (("mean_rad", "Average"), ("max_rad", "Max"))]

    return ("table", header, _with_references(est, rows_of, references))


def _table3_rows(source: str, values: dict, marks) -> list:
    """Reference rows: ``values[angle][stat]`` at 10 s (Table 3's time), dashes elsewhere."""
    return [[source, label] + [_fmt(values[a][stat]) if m == 10.0 else "—" for m in marks for a in ANGLES]
            for stat, label in (("mean_rad", "Average"), ("max_rad", "Max"))]


def _noise_table(est: dict, references: list) -> tuple:
    header = ["estimator", "row", "|δθ̇| (rad/s)", "|δφ̇| (rad/s)"]

    def rows_of(name, s):
        return [[f"`{name}`", label, _zero_cell(s["rate_noise"]["theta_dot"][key], s),
                 _zero_cell(s["rate_noise"]["phi_dot"][key], s)]
                for key, label in (("p60_rad_s", "60 %"), ("p90_rad_s", "90 %"))]

    return ("table", header, _with_references(est, rows_of, references))


def _table4_rows(source: str, values: dict) -> list:
    return [[source, label, _fmt(values["theta_dot"][key]), _fmt(values["phi_dot"][key])]
            for key, label in (("p60_rad_s", "60 %"), ("p90_rad_s", "90 %"))]


#: Row label of the rest noise study's cross-check rows (written into reports as it was; the
#: study itself lives in :mod:`ranger_est.reports.noise_study`).
_STUDY_LABEL = "sensors.noise_study"


def _dataset_blocks(name: str, est: dict, marks, settings: BenchSettings, study: dict | None = None) -> list:
    table3 = _table3_rows("paper, Table 3", PAPER_TABLE3, marks)
    table4 = _table4_rows("paper, Table 4", PAPER_TABLE4)
    if study is not None and study.get("status") == "ok":
        table3 += _table3_rows(_STUDY_LABEL, study["table3"], marks)
        table4 += _table4_rows(_STUDY_LABEL, study["table4"])
    b = []
    b.append(("h3", "Drift (the form of the paper's Table 3)"))
    b.append(("p", (
        "Mean and max over trials of |estimate − truth| at the first tick at least T after the start "
        "of integration. The paper's values (robot at rest right after gyro calibration, after 10 s: "
        "the conditions of `rest-standby`) stand beside the legacy row; a dash is a time the trials "
        "do not reach."
    )))
    b.extend(_with_zero_note(_drift_table(est, marks, table3)))
    b.append(("h3", "Rate noise (the form of the paper's Table 4)"))
    b.append(("p", (
        f"Bounds holding {_percent(settings.noise_fractions[0])} and {_percent(settings.noise_fractions[1])} of "
        f"|rate error| samples in the first {settings.noise_window_s:g} s after the start of "
        "integration, pooled over trials."
    )))
    b.extend(_with_zero_note(_noise_table(est, table4)))
    if study is not None:
        b.append(("p", _study_text(study)))
    b.append(("img", f"rate_noise_{name}.png", f"{name}: rate-error histograms with the 60 % / 90 % bounds"))
    b.extend(_accuracy_blocks(est))
    b.append(("img", f"error_{name}.png", f"{name}: estimate error vs time, first trial"))
    b.extend(_failed_blocks(est))
    return b


def _study_text(study: dict) -> str:
    if study.get("status") != "ok":
        return f"The sensor noise study is not in this report: {study.get('reason', 'unavailable')}."
    return (
        f"`{_STUDY_LABEL}` rows: the sensor package's own reproduction of Tables 3 and 4 "
        f"(`rest_noise_study`: GyroZero over {study['calibration_s']:g} s, then the Table 2 integration, "
        f"{study['trials']} trials of {study['seconds']:g} s from seed {study['seed']}; its drift is the "
        "change of the error since calibration and its noise uses every tick after calibration), a "
        "cross-check of the sensor model the estimators run on."
    )


def _accuracy_blocks(est: dict) -> list:
    ok = _ok(est)
    if not ok:
        return []
    header = ["estimator", "RMSE θ (rad)", "RMSE θ̇ (rad/s)", "RMSE φ (rad)", "RMSE φ̇ (rad/s)",
              "RMSE stance (rad)", "RMSE swing (rad)", "max |δθ| (rad)", "max |δφ| (rad)"]
    rows = []
    for name, s in ok.items():
        r, m = s["rmse"], s["max_abs_error"]
        rows.append([f"`{name}`"] + [_zero_cell(r[k], s) for k in (
            "theta_rad", "theta_dot_rad_s", "phi_rad", "phi_dot_rad_s", "stance_leg_angle_rad",
            "swing_leg_angle_rad")] + [_zero_cell(m["theta_rad"], s), _zero_cell(m["phi_rad"], s)])
    b = [("h3", "Accuracy over the whole trial")] + _with_zero_note(("table", header, rows))
    health = [[f"`{n}`", _fmt(s["gated"]["gated_measurements"]), _fmt(s["gated"]["ticks_with_gating"]),
               _fmt(s["resets"]), _fmt(s["input_missing_ticks"]), _fmt(s["ticks"])] for n, s in ok.items()]
    b.append(("table", ["estimator", "gated measurements", "ticks with gating", "resets",
                        "ticks input missing", "ticks"], health))
    nees = [[f"`{n}`", flag_cell(_fmt(s["nees"]["mean_nees"]), nees_verdict(s["nees"]) is not None),
             f"{_fmt(s['nees']['band_lower'])} – {_fmt(s['nees']['band_upper'])}",
             _fmt(s["nees"]["fraction_in_band"]), _fmt(s["nees"]["n_runs"]), nees_verdict(s["nees"]) or "consistent"]
            for n, s in ok.items() if s["nees"]]
    if nees:
        b.append(("p", "NEES of the 4 states for the estimators with a covariance (consistent: mean 4, "
                       "the trial-averaged NEES inside the 95 % chi-square band 95 % of the time)."))
        b.append(("table", ["estimator", "mean NEES", "95 % band", "fraction in band", "runs", "verdict"], nees))
        if any(row[-1] != "consistent" for row in nees):
            b.append(("p", NEES_NOTE))
    no_cov = [n for n, s in ok.items() if not s["nees"]]
    if no_cov:
        b.append(("p", "No covariance (no NEES): " + ", ".join(f"`{n}`" for n in no_cov) + "."))
    return b


def _closed_loop_blocks(closed: dict | None) -> list:
    if closed is None:
        return []
    b = [("h2", "Closed loop: does the robot balance with this estimator?")]
    if closed.get("status") != "ok":
        b.append(("p", f"Not in this report: {closed.get('reason', 'unavailable')}."))
        return b
    b.append(("p", (
        f"{closed['trials']} seeded trials per estimator and controller (seed {closed['seed']}, common "
        "hold poses and sensor realizations): gyro calibration held near balance, then balance mode "
        f"and full release (paper, Section 5). Balanced: still up {closed['balance_s']:g} s after the "
        "release; Wilson 95 % interval. Times to fall are over the trials that fell; torque and θ "
        "error RMS pooled over the balance-mode ticks of all trials, torque peak the median "
        "dominant frequency (ranger_est.loop.monte_carlo.summarize, as ranger-est balance)."
    )))
    rows, failed = [], []
    for r in closed["results"]:
        if r["status"] != "ok":
            failed.append([f"`{r['estimator']}`", r["controller"], r["message"]])
            continue
        lo, hi = r["balanced_ci95"]
        rows.append([f"`{r['estimator']}`", r["controller"], _fmt(r["balanced_fraction"]),
                     f"{_fmt(lo, 2)} – {_fmt(hi, 2)}", _fmt(r["median_time_to_fall_s"]),
                     _fmt(r["min_time_to_fall_s"]), _fmt(r["torque_rms_nm"]), _fmt(r["torque_peak_hz"]),
                     _fmt(r["theta_error_rms_rad"]), _fmt(r["saturated_fraction"])])
    b.append(("table", ["estimator", "controller", "balanced fraction", "95 % interval",
                        "median time to fall (s)", "first fall (s)", "torque RMS (N m)",
                        "torque peak (Hz)", "θ error RMS (rad)", "saturated fraction"], rows))
    if failed:
        b.append(("p", "Pairs that could not run in the loop:"))
        b.append(("table", ["estimator", "controller", "error"], failed))
    b.append(("img", "closed_loop.png", "closed-loop θ and hip torque, trial 0, one line per estimator"))
    return b


def _legacy_blocks(info: dict | None) -> list:
    if info is None:
        return []
    b = [("h2", "The legacy estimator's own variables (Figures C-12 and C-13)")]
    if info.get("status") != "ok":
        b.append(("p", f"Not in this report: {info.get('reason', 'unavailable')}."))
        return b
    b.append(("p", (
        f"Walking dataset, seed {info['seed']}, in the legacy sign convention (+ from vertical to back). "
        "C-12: AngleStanceLeg, AngleSwingLeg, AngleGyroInner and AngleGyroOuter through heel-strike "
        "resets (dotted lines), true stance and swing angles dashed. C-13: the same walk with automatic "
        f"gyro calibration on and the inner GyroGain started at half its nominal value; after "
        f"{info['c13_resets']} resets GyroGain / nominal is "
        f"{_fmt(info['c13_final_gain_over_nominal']['inner'])} (inner) and "
        f"{_fmt(info['c13_final_gain_over_nominal']['outer'])} (outer; the simulated gyros' true gains "
        "differ from nominal by their gain errors)."
    )))
    b.append(("img", "c12_leg_angles.png", "Figure C-12 style: leg angles through heel-strikes"))
    b.append(("img", "c13_gyro_calibration.png", "Figure C-13 style: automatic gyro calibration"))
    return b


def _throughput_blocks(throughput: dict | None) -> list:
    b = [("h2", "Estimator throughput")]
    if throughput is None:
        b.append(("p", (
            "Not measured: wall-clock numbers differ between runs, so they are left out of the "
            "reproducible report. Run with --timing to add them, or see benchmarks/run.py."
        )))
        return b
    rows = []
    for name, per in throughput.items():
        for dataset, t in per.items():
            rows.append([f"`{name}`", dataset, _fmt(t["ticks"]), _fmt(t["ticks_per_s"])])
    b.append(("p", "Batch run over the first trial's frames (machine-dependent)."))
    b.append(("table", ["estimator", "dataset", "ticks", "ticks/s"], rows))
    return b


def _provenance_blocks(results: dict) -> list:
    env = results["environment"]
    s = results["settings"]
    return [
        ("h2", "Provenance"),
        ("p", (
            f"ranger_est {results['library_version']}; Python {env['python']}, numpy {env['numpy']}, "
            f"scipy {env['scipy']}, matplotlib {env['matplotlib']}. Settings: "
            + ", ".join(f"{k} = {strict_json.dumps(v, indent=None)}" for k, v in s.items())
            + ". Every number of the tables, each dataset's robot, sensor and scenario parameters "
            "and the seeds are in results.json."
        )),
    ]


def log_document(results: dict, settings: BenchSettings) -> list:
    """A log report's blocks, from its ``results.json`` document."""
    log = results["log"]
    b: list = [("h1", f"ranger_est: report on the log `{log['path']}`")]
    inp = log["input"]
    b.append(("p", (
        f"{log['ticks']} usable ticks; truth {'present' if log['has_truth'] else 'absent'}. "
        f"Input: {inp['duplicate_timestamps']} duplicate and {inp['out_of_order_timestamps']} "
        f"out-of-order timestamps dropped, {inp['gaps']} gaps, "
        f"{inp['ticks_flagged_input_missing']} ticks flagged input missing. "
        + ("The log is one trial, so each table's Average and Max coincide. " if log["has_truth"] else "")
        + f"Library version {results['library_version']}."
    )))
    b.append(("toc",))
    b.extend(_estimator_list(results))
    if log.get("log_shows"):
        b.extend(_log_shows_blocks(log))
    if log["skipped"]:
        b.append(("table", ["estimator", "skipped"], [[f"`{n}`", r] for n, r in log["skipped"].items()]))
    est = log["estimators"]
    if log["has_truth"]:
        b.extend(_dataset_blocks("log", est, settings.drift_marks_s, settings)[:-1])
        b.append(("img", "error_log.png", "estimate error vs time"))
        b.extend(_failed_blocks(est))
    else:
        b.extend(_no_truth_blocks(results, settings))
        b.extend(_failed_blocks(est))
    b.extend(consistency_blocks(log.get("consistency") or {}))
    b.extend(_provenance_blocks(results))
    return b


def _log_shows_blocks(log: dict) -> list:
    """What a log too sparse for an estimator shows (``datasets.sparse``)."""
    shows = log["log_shows"]
    c = shows["contacts"]
    b = [("h2", "What the sparse log shows"),
         ("p", " ".join(log["too_sparse"].values()) + f". Steps counted from the contact channels: "
               f"{c['steps']} (heel-strikes of both leg pairs; a lower bound when a stance or swing "
               "phase is shorter than the contact interval).")]
    rows = [[leg, _fmt(c[leg]["readings"]), _fmt(c[leg]["loaded_fraction"]), _fmt(c[leg]["heel_strikes"])]
            for leg in ("outer", "inner")]
    b.append(("table", ["leg pair", "contact readings", "loaded fraction", "heel-strikes"], rows))
    if shows["robot_estimates"]:
        rows = [[f"`{n}`", _fmt(e["readings"]), _fmt(e["median_interval_ms"]), _fmt(e["last"]), _fmt(e["min"]),
                 _fmt(e["max"]), _fmt(e["mean"])] for n, e in shows["robot_estimates"].items()]
        b.append(("table", ["robot's own estimate", "readings", "interval (ms)", "last", "min", "max", "mean"], rows))
    return b


def _no_truth_blocks(results: dict, settings: BenchSettings) -> list:
    log = results["log"]
    ok = _ok(log["estimators"])
    b = [("h2", "Rate noise without truth")]
    b.append(("p", (
        f"|rate − centred moving mean over {log['highpass_window_ticks']} ticks|: the "
        f"{_percent(settings.noise_fractions[0])} and {_percent(settings.noise_fractions[1])} bounds. Motion faster "
        "than the window counts as noise, so on a moving robot these are upper bounds."
    )))
    rows = []
    for name, s in ok.items():
        for key, label in (("p60_rad_s", "60 %"), ("p90_rad_s", "90 %")):
            n = s["rate_noise_highpass"]
            rows.append([f"`{name}`", label, _fmt(n["theta_dot"][key]), _fmt(n["phi_dot"][key])])
    b.append(("table", ["estimator", "row", "θ̇ (rad/s)", "φ̇ (rad/s)"], rows))
    b.append(("h2", "Innovations: gating and resets"))
    rows = []
    for name, s in ok.items():
        c = s["reset_corrections"]
        rows.append([f"`{name}`", _fmt(s["gated"]["gated_measurements"]), _fmt(s["resets"]),
                     _fmt(c["theta"]["rms_correction_rad"]), _fmt(c["stance_leg_angle"]["rms_correction_rad"]),
                     _fmt(c["swing_leg_angle"]["rms_correction_rad"]), _fmt(s["input_missing_ticks"])])
    b.append(("table", ["estimator", "gated measurements", "resets", "RMS θ correction (rad)",
                        "RMS stance correction (rad)", "RMS swing correction (rad)", "ticks input missing"], rows))
    agreement = results.get("agreement") or {}
    if agreement:
        b.append(("h2", "Agreement between estimators"))
        rows = [[pair, _fmt(v["theta_rad"]), _fmt(v["theta_dot_rad_s"]), _fmt(v["phi_rad"]), _fmt(v["phi_dot_rad_s"])]
                for pair, v in agreement.items()]
        b.append(("table", ["pair", "RMS Δθ (rad)", "RMS Δθ̇ (rad/s)", "RMS Δφ (rad)", "RMS Δφ̇ (rad/s)"], rows))
    b.append(("img", "estimates_log.png", "estimates vs time"))
    return b


def _percent(fraction: float) -> str:
    return f"{100 * fraction:g} %"


def _mark_label(mark_s: float) -> str:
    if mark_s >= 60 and mark_s % 60 == 0:
        minutes = int(mark_s // 60)
        return f"{minutes} min"
    return f"{mark_s:g} s"
