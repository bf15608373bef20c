"""Figures of the benchmark report, drawn from arrays the report hands in (no estimation here).

Each builder returns a :class:`matplotlib.figure.Figure` made on the Agg canvas (no pyplot, no
global state); :func:`png_bytes` renders it at a fixed DPI without the "Software" text chunk, so
the same inputs give the same bytes.

===============================  ============================================================
builder                          content
===============================  ============================================================
:func:`error_vs_time`            estimate minus truth of theta, phi, theta_dot, phi_dot
:func:`rate_noise_histograms`    |rate error| histograms with the 60 % / 90 % bounds (Table 4)
:func:`leg_angle_overlay`        Figure C-12: stance, swing and gyro angles through heel-strikes
:func:`gyro_calibration`         Figure C-13: gyro gains and offsets while auto-calibrating
:func:`closed_loop_traces`       closed-loop theta and hip torque per estimator
===============================  ============================================================
"""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

#: Resolution of every report PNG, dots per inch.
DPI = 100
#: Most points per line in a time plot (assumption: more are not visible at :data:`DPI`).
PLOT_POINTS = 4000
_PNG_METADATA = {"Software": None}  # no version string or date: reproducible bytes
_STATE_LABELS = (  # panel order: angles on top, rates below; (symbol, unit, state index)
    (r"\theta", "rad", 0),
    (r"\phi", "rad", 2),
    (r"\dot\theta", "rad/s", 1),
    (r"\dot\phi", "rad/s", 3),
)


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes at :data:`DPI`, without metadata that changes between runs."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, metadata=_PNG_METADATA)
    return buffer.getvalue()


def plot_stride(n_ticks: int) -> slice:
    """Every k-th tick, so that ``n_ticks`` ticks plot as at most :data:`PLOT_POINTS` points."""
    return slice(None, None, max(1, -(-n_ticks // PLOT_POINTS)))


def _finish(ax, xlabel: str, ylabel: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def error_vs_time(t_s: np.ndarray, errors: Mapping[str, np.ndarray], title: str, *,
                  quantity: str = "error") -> Figure:
    """Estimate error vs time, one line per estimator, one panel per state.

    Parameters
    ----------
    t_s : (n,) array, s
        Time since the start of the log.
    errors : mapping name -> (n, 4) array
        Estimate minus truth, state order [theta, theta_dot, phi, phi_dot] (rad, rad/s).
    title : str
    quantity : {"error", "estimate"}
        ``"estimate"`` labels the panels with the states themselves (a log without truth).
    """
    if quantity not in ("error", "estimate"):
        raise ValueError(f"quantity must be 'error' or 'estimate', got {quantity!r}")
    prefix = r"\delta" if quantity == "error" else ""
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for i, (ax, (symbol, unit, k)) in enumerate(zip(axes, _STATE_LABELS, strict=True)):
        for name, err in errors.items():
            ax.plot(t_s, err[:, k], lw=0.8, label=name)
        _finish(ax, "time t (s)" if i >= 2 else "", f"${prefix}{symbol}$ ({unit})")
    axes[0].legend(loc="best", fontsize="small")
    fig.suptitle(title)
    return fig


def rate_noise_histograms(
    rate_errors: Mapping[str, tuple[np.ndarray, np.ndarray]],
    bounds: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str,
    paper_bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> Figure:
    """Histograms of |theta_dot error| and |phi_dot error| per estimator, with Table 4 bounds.

    Parameters
    ----------
    rate_errors : mapping name -> (theta_dot error, phi_dot error), arrays in rad/s
    bounds : mapping name -> ((p60, p90) of theta_dot, (p60, p90) of phi_dot), rad/s
        Drawn as dashed (60 %) and dotted (90 %) lines in the estimator's colour. An estimator
        whose errors are all zero (the truth oracle) is only named in the legend.
    title : str
    paper_bounds : ((p60, p90) theta_dot, (p60, p90) phi_dot), optional
        The paper's Table 4, drawn in black.
    """
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    for j, (ax, label) in enumerate(zip(axes, (r"$|\delta\dot\theta|$ (rad/s)", r"$|\delta\dot\phi|$ (rad/s)"), strict=True)):
        finite = [np.abs(e[j][np.isfinite(e[j])]) for e in rate_errors.values()]
        top = max((float(np.quantile(a, 0.995)) for a in finite if a.size), default=1.0)
        if paper_bounds is not None:
            top = max(top, 1.2 * paper_bounds[j][1])
        edges = np.linspace(0.0, top if top > 0 else 1.0, 61)
        for i, (name, a) in enumerate(zip(rate_errors, finite, strict=True)):
            colour = f"C{i}"
            if a.size and a.max() == 0.0:
                # an exact estimate (the truth oracle) is a spike at 0 that would flatten the rest
                ax.plot([], [], color=colour, label=f"{name} (all zero, not drawn)")
                continue
            if a.size:
                ax.hist(a, bins=edges, histtype="step", density=True, color=colour, label=name)
            p60, p90 = bounds[name][j]
            if np.isfinite(p60):
                ax.axvline(p60, color=colour, ls="--", lw=0.8)
                ax.axvline(p90, color=colour, ls=":", lw=0.8)
        if paper_bounds is not None:
            ax.axvline(paper_bounds[j][0], color="k", ls="--", lw=1.0, label="paper 60 %")
            ax.axvline(paper_bounds[j][1], color="k", ls=":", lw=1.0, label="paper 90 %")
        _finish(ax, label, "density (1/(rad/s))")
    axes[0].legend(loc="upper right", fontsize="small")
    fig.suptitle(title)
    return fig


def leg_angle_overlay(
    t_s: np.ndarray,
    curves: Mapping[str, np.ndarray],
    heel_strikes_s: np.ndarray,
    title: str,
    truth: Mapping[str, np.ndarray] | None = None,
) -> Figure:
    """Figure C-12 style: leg angle measurements over steps, heel-strikes marked.

    Parameters
    ----------
    t_s : (n,) array, s
    curves : mapping label -> (n,) array, rad
        E.g. ``AngleStanceLeg``, ``AngleSwingLeg``, ``AngleGyroInner``, ``AngleGyroOuter``
        (the legacy estimator's variables, in its own sign convention, as the paper plots them),
        or any estimator's stance/swing angles.
    heel_strikes_s : (m,) array, s
        Times of heel-strike, drawn as vertical lines.
    title : str
    truth : mapping label -> (n,) array, optional
        True angles in the same convention, drawn thin and black.
    """
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax = fig.subplots()
    colours = {"AngleStanceLeg": "0.4", "AngleSwingLeg": "tab:red", "AngleGyroInner": "tab:green", "AngleGyroOuter": "tab:blue"}
    for i, (label, y) in enumerate(curves.items()):
        ax.plot(t_s, y, lw=1.2, color=colours.get(label, f"C{i}"), label=label)
    for label, y in (truth or {}).items():
        ax.plot(t_s, y, lw=0.6, color="k", ls="--", label=label)
    for t in np.asarray(heel_strikes_s, dtype=float):
        ax.axvline(t, color="0.7", lw=0.6, ls=":")
    _finish(ax, "time t (s)", "leg angle (rad)")
    ax.legend(loc="upper right", fontsize="small", ncols=2)
    ax.set_title(title)
    return fig


def gyro_calibration(
    step_s: np.ndarray,
    gain_ratio: Mapping[str, np.ndarray],
    offset_rad_s: Mapping[str, np.ndarray],
    title: str,
    heel_strike_error_rad: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    *,
    gain_label: str = "gain / true gain",
    offset_label: str = "offset error (rad/s)",
) -> Figure:
    """Figure C-13 style: automatic gyro calibration converging.

    Parameters
    ----------
    step_s : (n,) array, s
        Time of each sample (e.g. every tick, or every heel-strike).
    gain_ratio : mapping gyro label -> (n,) array
        Estimator's gyro gain divided by a reference gain (the true or the nominal one).
    offset_rad_s : mapping gyro label -> (n,) array, rad/s
        Estimator's gyro offset minus a reference (the true offset, or its initial value).
    title : str
    heel_strike_error_rad : mapping label -> (times_s, values_rad), optional
        Integrated minus kinematically determined leg angle at each heel-strike reset (panel a).
    gain_label, offset_label : str
        Axis labels naming the references.
    """
    panels = 3 if heel_strike_error_rad else 2
    fig = Figure(figsize=(10, 2.6 * panels + 0.6), layout="constrained")
    axes = list(fig.subplots(panels, 1, sharex=True))
    if heel_strike_error_rad:
        ax = axes.pop(0)
        for label, (t, y) in heel_strike_error_rad.items():
            ax.plot(t, y, marker=".", lw=0.8, label=label)
        ax.axhline(0.0, color="k", lw=0.6)
        _finish(ax, "", "integrated - kinematic (rad)")
        ax.legend(loc="upper right", fontsize="small")
        ax.set_title("(a) agreement at heel-strike")
    gyro_panels = ((gain_ratio, 1.0, "", gain_label, "lower right", "(b) gyro gains"),
                   (offset_rad_s, 0.0, "time t (s)", offset_label, "upper right", "(c) gyro offsets"))
    for ax, (series, reference, xlabel, ylabel, corner, caption) in zip(axes, gyro_panels, strict=True):
        for label, y in series.items():
            ax.plot(step_s, y, lw=1.0, label=label)
        ax.axhline(reference, color="k", lw=0.6)
        _finish(ax, xlabel, ylabel)
        ax.legend(loc=corner, fontsize="small")
        ax.set_title(caption)
    fig.suptitle(title)
    return fig


def closed_loop_traces(
    traces: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    title: str,
    saturation_nm: float | None = None,
) -> Figure:
    """Closed-loop stance angle theta and hip torque vs time, one line per estimator.

    Parameters
    ----------
    traces : mapping name -> (t_s, theta_rad, torque_nm), (n,) arrays each
        True theta of the plant and the hip torque applied, for one trial per estimator.
    title : str
    saturation_nm : float, optional
        Torque limit, drawn as dotted lines.
    """
    fig = Figure(figsize=(10, 6), layout="constrained")
    ax_theta, ax_torque = fig.subplots(2, 1, sharex=True)
    for name, (t, theta, torque) in traces.items():
        ax_theta.plot(t, theta, lw=0.9, label=name)
        ax_torque.plot(t, torque, lw=0.6, label=name)
    if saturation_nm is not None:
        for sign in (1.0, -1.0):
            ax_torque.axhline(sign * saturation_nm, color="0.5", lw=0.8, ls=":")
    _finish(ax_theta, "", r"stance leg $\theta$ (rad)")
    _finish(ax_torque, "time t (s)", "hip torque T (N m)")
    ax_theta.legend(loc="upper right", fontsize="small")
    fig.suptitle(title)
    return fig
