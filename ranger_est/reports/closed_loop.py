"""The closed-loop comparison as files: its table (Markdown, JSON), figures and one trial's log.

``ranger-est balance --compare`` runs every (estimator, controller) pair on the same seeded
trials (:func:`ranger_est.loop.monte_carlo.compare`), and the main job a second comparison on the
robot as it is (:meth:`ranger_est.loop.config.ClosedLoopConfig.robot_as_it_is`); this module
renders them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import __version__, strict_json
from ..datasets.atomic import atomic_output, check_output
from ..datasets.closed_loop_log import write_trial_log
from ..datasets.metadata import to_jsonable
from ..loop.config import ClosedLoopConfig
from ..loop.engines import run_trial
from ..loop.monte_carlo import Comparison
from .figures import png_bytes


def study_settings(config: ClosedLoopConfig, seed: int, trials: int) -> dict:
    """Every setting of a study as ``ranger-est balance`` names it (release, hip encoder site,
    X axis, friction, model error, estimator options, seconds), with the seed, the trials per
    pair and the library's version."""
    return {**config.settings(), "seed": seed, "trials": trials, "library_version": __version__}


def comparison_json(comparison: Comparison) -> dict:
    """The comparison as a JSON-ready document: its settings, the best pair, one row per pair,
    and the full configuration."""
    best = comparison.best_pair()
    return {
        "settings": study_settings(comparison.config, comparison.seed, comparison.trials),
        "estimators": list(comparison.estimators),
        "controllers": list(comparison.controllers),
        "best_pair": {"estimator": best[0], "controller": best[1]},
        "results": [comparison.summaries[p].as_json() for p in comparison.pairs()],
        "config": to_jsonable(comparison.config),
    }


def study_size(comparison: Comparison, robot: Comparison | None = None) -> dict:
    """The size of a study (one comparison, or the main job's two tables): tables, pairs, trials
    per pair, trial length (s after the release), trials in all and their simulated seconds (the
    upper bound: a trial that falls ends there)."""
    tables = [comparison] if robot is None else [comparison, robot]
    trials = sum(len(c.summaries) * c.trials for c in tables)
    return {
        "tables": len(tables),
        "pairs": sum(len(c.summaries) for c in tables),
        "trials_per_pair": comparison.trials,
        "seconds_per_trial": comparison.config.balance_s,
        "trials": trials,
        "trial_seconds_at_most": sum(len(c.summaries) * c.trials * c.config.balance_s for c in tables),
    }


def study_size_markdown(comparison: Comparison, robot: Comparison | None = None) -> str:
    """One line stating the study's size (:func:`study_size`)."""
    tables = [comparison] if robot is None else [comparison, robot]
    parts = [f"{len(c.estimators)} estimators x {len(c.controllers)} controllers x {c.trials} trials"
             for c in tables]
    size = study_size(comparison, robot)
    return (f"Study: {size['trials']} trials of {comparison.config.balance_s:g} s after the release "
            f"({' + '.join(parts)}); balanced means still up {comparison.config.balance_s:g} s after "
            "the release.")


def _conditions(config: ClosedLoopConfig) -> str:
    s = config.settings()
    error = s["model_error"]
    parts = [f"{s['release']} release", f"hip encoder on the {s['hip_encoder']}",
             "accelerometer Z + X" if s["x_axis"] else "accelerometer Z",
             "hip friction " + ("off" if s["friction"] == "off" else
                                f"{s['friction_coulomb_nm']:g} N m + {100 * s['friction_current_ratio']:g} % of the torque"),
             "masses and centres of mass as modelled" if not (error["mass_fraction"] or error["com_offset_m"])
             else f"masses within +-{100 * error['mass_fraction']:g} %, centres of mass within "
                  f"+-{100 * error['com_offset_m']:g} cm of the model"]
    return ", ".join(parts)


def comparison_markdown(comparison: Comparison, title: str | None = None) -> str:
    """The comparison table (one row per pair) as Markdown, under ``title`` if given."""
    lines = [f"## {title}", ""] if title else []
    lines += [
        f"Closed-loop balance: {comparison.trials} seeded trials (seed {comparison.seed}) of "
        f"{comparison.config.balance_s:g} s after the release, per pair; {_conditions(comparison.config)}.",
        "",
        "| estimator | controller | balanced | 95 % CI | median time to fall (s) | torque RMS (N m) "
        "| torque > 5 Hz RMS (N m) | at (Hz) | theta error RMS (rad) | hip swing RMS (rad) | non-finite |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def num(value, fmt):
        return "-" if value is None or not math.isfinite(value) else format(value, fmt)

    for pair in comparison.pairs():
        s = comparison.summaries[pair]
        lo, hi = s.balanced_ci95
        lines.append(
            f"| {s.estimator} | {s.controller} | {100 * s.balanced_fraction:.0f} % "
            f"| {100 * lo:.0f}-{100 * hi:.0f} % | {num(s.median_time_to_fall_s, '.2f')} "
            f"| {num(s.torque_rms_nm, '.3f')} | {num(s.torque_hf_rms_nm, '.3f')} "
            f"| {num(s.torque_hf_peak_hz, '.1f')} | {num(s.theta_error_rms_rad, '.4f')} "
            f"| {num(s.hip_swing_rms_rad, '.3f')} | {s.nonfinite_estimates} |"
        )
    best = comparison.best_pair()
    s = comparison.summaries[best]
    notes = ("The lqg controller runs its own Kalman filter: its rows are the same for every estimator, "
             "and its theta error is its filter's. " if "lqg" in comparison.controllers else "")
    lines += ["", f"Best pair: {best[0]} + {best[1]}, {100 * s.balanced_fraction:.0f} % balanced.",
              notes + "Non-finite: balance-mode ticks whose estimate was not finite (the controller "
              "then commands no torque)."]
    return "\n".join(lines) + "\n"


#: Files :func:`write_comparison` writes into its directory.
COMPARISON_FILES = ("compare.md", "compare.json", "typical_trial_lqr.png",
                    "typical_trial_best.png", "time_to_fall.png", "best_trial.mcap")


#: Titles of the main job's two tables (:func:`main_job_markdown`).
NOMINAL_TITLE = "The robot as modelled (Table 1 masses, no hip friction)"
ROBOT_TITLE = "The robot as it is (hardware-facts hip friction, masses +-10 %, centres of mass +-1 cm)"


def main_job_markdown(comparison: Comparison, robot: Comparison | None = None, note: str = "") -> str:
    """The study's size (followed by ``note`` if given), the comparison's table, and with
    ``robot`` a second one for the robot as it is."""
    head = study_size_markdown(comparison, robot) + (f" {note}" if note else "") + "\n\n"
    if robot is None:
        return head + comparison_markdown(comparison)
    return head + comparison_markdown(comparison, NOMINAL_TITLE) + "\n" + comparison_markdown(robot, ROBOT_TITLE)


def main_job_json(comparison: Comparison, robot: Comparison | None = None) -> dict:
    """:func:`comparison_json` with the study's size (:func:`study_size`) under ``"study"``, and
    ``robot``'s comparison under ``"robot_as_it_is"``."""
    doc = comparison_json(comparison)
    doc["study"] = study_size(comparison, robot)
    if robot is not None:
        doc["robot_as_it_is"] = comparison_json(robot)
    return doc


def check_comparison_outputs(out_dir, force: bool = False) -> None:
    """Raise before any work if :func:`write_comparison` could not write into ``out_dir`` (not a
    directory, or one of :data:`COMPARISON_FILES` there without ``force``)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output {out} is not a directory")
    for name in COMPARISON_FILES:
        check_output(out / name, force)


def _put(out: Path, name: str, data: bytes, force: bool, written: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with atomic_output(out / name, force=force) as f:
        f.write(data)
    written[name] = str(out / name)


def write_comparison_tables(out_dir, comparison: Comparison, *, robot: Comparison | None = None,
                            force: bool = False, note: str = "") -> dict[str, str]:
    """compare.md and compare.json of :func:`write_comparison`; returns file name -> path."""
    out, written = Path(out_dir), {}
    _put(out, "compare.md", main_job_markdown(comparison, robot, note).encode(), force, written)
    _put(out, "compare.json", (strict_json.dumps(main_job_json(comparison, robot), sort_keys=True) + "\n").encode(),
         force, written)
    return written


def write_comparison_figures(out_dir, comparison: Comparison, *, force: bool = False) -> dict[str, str]:
    """The figures and the MCAP log of :func:`write_comparison` (of ``comparison``, the first
    table); returns file name -> path."""
    out, written = Path(out_dir), {}
    config, seed = comparison.config, comparison.seed
    best = comparison.best_pair()
    recorded = {}
    for controller in dict.fromkeys(("lqr", best[1])):
        if controller not in comparison.controllers:
            continue
        for estimator in comparison.estimators:
            recorded[(estimator, controller)] = run_trial(config, estimator, controller, seed, 0, record=True)
    for name, controller in (("typical_trial_lqr.png", "lqr"), ("typical_trial_best.png", best[1])):
        traces = {e: recorded[(e, controller)] for e in comparison.estimators if (e, controller) in recorded}
        if traces:
            _put(out, name, png_bytes(trial_figure(traces, config, f"trial 0, controller {controller}")), force,
                 written)
    _put(out, "time_to_fall.png", png_bytes(survival_figure(comparison)), force, written)
    best_trial = recorded.get(best) or run_trial(config, best[0], best[1], seed, 0, record=True)
    out.mkdir(parents=True, exist_ok=True)
    write_trial_log(out / "best_trial.mcap", best_trial, config, seed, force=force)
    written["best_trial.mcap"] = str(out / "best_trial.mcap")
    return written


def write_comparison(out_dir, comparison: Comparison, *, robot: Comparison | None = None,
                     force: bool = False, note: str = "") -> dict[str, str]:
    """Write the table (Markdown, JSON), figures and one trial's MCAP log into ``out_dir``; with
    ``robot``, the robot-as-it-is comparison's table joins both tables (its own figures are not
    drawn). ``note`` follows the study's size in compare.md (e.g. how to run the full study).

    Each file appears whole or not at all (temporary file and rename); an existing file is
    replaced only with ``force`` (:func:`check_comparison_outputs`, before anything is written).
    The figures re-run trial 0 recorded: the paper's ``lqr`` with every estimator, and every
    estimator with the best pair's controller; the MCAP log holds the frames, truth and estimates
    of trial 0 of the best pair (for Foxglove, or ``ranger-est replay``). Same comparison, same
    bytes. The two halves are :func:`write_comparison_tables` and
    :func:`write_comparison_figures` (the main job draws the figures while the second table runs).

    Returns
    -------
    dict
        File name -> path written.
    """
    check_comparison_outputs(out_dir, force)
    written = write_comparison_tables(out_dir, comparison, robot=robot, force=force, note=note)
    written.update(write_comparison_figures(out_dir, comparison, force=force))
    return written


def trial_figure(traces: dict, config: ClosedLoopConfig, title: str):
    """theta, phi, hip torque and the theta estimate error vs time, one line per estimator.

    ``traces`` maps estimator name -> recorded :class:`TrialResult`; t = 0 at the release.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for name, result in traces.items():
        s = result.series
        t = (np.arange(len(s.truth)) - s.release_tick) * config.dt_s
        phi = s.truth["theta_inner"] - s.truth["theta_outer"]
        label = name + ("" if result.balanced else f" (fell at {result.fall_time_s:.2f} s)")
        axes[0].plot(t, s.truth["theta_outer"], lw=0.8, label=label)
        axes[1].plot(t, phi, lw=0.8)
        axes[2].plot(t, s.applied_nm, lw=0.5)
        axes[3].plot(t, s.estimates["theta"] - s.truth["theta_outer"], lw=0.8)
    for sign in (1.0, -1.0):
        axes[2].axhline(sign * config.actuator.saturation_nm, color="0.5", lw=0.8, ls=":")
    labels = (r"stance leg $\theta$ (rad)", r"hip angle $\phi$ (rad)", "hip torque (N m)",
              r"$\hat\theta - \theta$ (rad)")
    for ax, label in zip(axes, labels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.axvline(0.0, color="0.6", lw=0.8)
    axes[-1].set_xlabel("time since the release (s)")
    axes[0].legend(loc="upper right", fontsize="small")
    fig.suptitle(title)
    return fig


def survival_figure(comparison: Comparison):
    """Fraction of trials still balanced vs time after the release: one panel per controller,
    one line per estimator (the distribution of the time to fall)."""
    from matplotlib.figure import Figure

    n_ctrl = len(comparison.controllers)
    cols = min(3, n_ctrl)
    rows = -(-n_ctrl // cols)
    fig = Figure(figsize=(4.2 * cols, 3.2 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, sharey=True)).ravel()
    horizon = comparison.config.balance_s
    for ax, controller in zip(axes, comparison.controllers, strict=False):
        for estimator in comparison.estimators:
            s = comparison.summaries[(estimator, controller)]
            falls = np.sort(np.array(s.fall_times_s, dtype=float))
            t = np.concatenate([[0.0], falls, [horizon]])
            up = 1.0 - np.concatenate([[0.0], np.arange(1, falls.size + 1), [falls.size]]) / s.trials
            ax.step(t, up, where="post", lw=1.2, label=estimator)
        ax.set_title(controller)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(True, alpha=0.3)
    for ax in axes[n_ctrl:]:
        ax.set_visible(False)
    axes[0].legend(loc="lower left", fontsize="small")
    fig.supxlabel("time since the release (s)")
    fig.supylabel("fraction still balanced")
    fig.suptitle(f"time to fall, {comparison.trials} trials per pair")
    return fig
