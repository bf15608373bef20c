"""PNG figures reproducing the paper's Section 4 results: Figures 3, 4, 5 and B-1 ... B-8.

Every figure is computed from the library (simulations and the bisection sweeps of
:mod:`ranger_est.sim.analyses`), drawn with matplotlib's Agg canvas (no pyplot, no global
state) and saved without a timestamp, so the same library version writes the same bytes.

=========  ==========================================================================
figure     content
=========  ==========================================================================
fig3       theta(0) = 0.04 rad, R = 0.03: (a) linear, (b) nonlinear with saturation
figB-1     theta(0) = 0.02 rad, as fig3
figB-2     theta(0) = 0.03 rad, as fig3 (first 10 s)
figB-3     theta(0) = 0.03 rad over the whole 30 s horizon (the paper's caption repeats
           B-2's; we draw the same case to the end of the horizon, where the slow mode settles)
fig4       theta*(R)
fig5       delta-theta*(R)
figB-4     real parts of the two closed-loop conjugate pairs vs R
figB-5     theta*, theta_dot*, phi*, phi_dot* vs R
figB-6     delta-theta*, delta-theta_dot*, delta-phi*, delta-phi_dot* vs R
figB-7     (a) theta* and (b) phi* vs delta m2 at R = 0.03; (c) theta* vs delta m2 for several R
figB-8     the four delta* vs delta m2 at R = 0.03 (theta output) and for the final design's
           output and R (centre of mass, R = 0.3)
=========  ==========================================================================
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..control.lqr import DEFAULT_DESIGN, PAPER_FINAL_DESIGN
from ..errors import OutputExistsError
from ..sim.analyses import (
    STATE_UNITS,
    closed_loop_eigenvalues,
    eigenvalue_pairs,
    max_initial_condition,
    max_measurement_offset,
)
from ..sim.batch import DEFAULT_CRITERION, BalanceCriterion
from ..sim.linear import simulate_linear
from ..sim.nonlinear import Response, simulate_nonlinear

_SYMBOL = {"theta": r"\theta", "theta_dot": r"\dot\theta", "phi": r"\phi", "phi_dot": r"\dot\phi"}
_PNG_METADATA = {"Software": None}  # no version string or date in the file
Progress = Callable[[Iterable[str], int, str], Iterator[str]]


@dataclass(frozen=True)
class FigureSettings:
    """Grids and tolerances of the sweeps behind Figures 4, 5 and B-4 ... B-8.

    Attributes
    ----------
    R_values : tuple of float
        Control weights of the R sweeps (default: 20 values, log-spaced from 1e-3 to 10).
    foot_masses_kg : tuple of float
        delta m2 grid of Figures B-7 and B-8, kg (default 0 ... 0.3 in 0.025 steps; the paper
        chose 0.2 as the largest reasonable mass, the grid goes past it to show the peaks).
    R_for_mass_curves : tuple of float
        The R of each curve of Figure B-7(c).
    tol_rad : float
        Bisection tolerance for angles (rad); rates use ``tol_rad`` rad/s. Default 1e-5, fine
        enough that the sub-percent trends of delta-theta* show as curves, not steps.
    criterion : BalanceCriterion
    """

    R_values: tuple[float, ...] = tuple(np.logspace(-3, 1, 20).tolist())
    foot_masses_kg: tuple[float, ...] = tuple(np.round(np.linspace(0.0, 0.3, 13), 6).tolist())
    R_for_mass_curves: tuple[float, ...] = (0.003, 0.03, 0.3, 3.0)
    tol_rad: float = 1e-5
    criterion: BalanceCriterion = field(default=DEFAULT_CRITERION)


#: The grids of the published figures.
DEFAULT_SETTINGS = FigureSettings()
#: Coarse grids for a quick look (and the tests).
QUICK_SETTINGS = FigureSettings(
    R_values=tuple(np.logspace(-3, 1, 6).tolist()),
    foot_masses_kg=(0.0, 0.1, 0.2, 0.3),
    R_for_mass_curves=(0.03, 3.0),
    tol_rad=1e-3,
)


def _response_figure(theta0: float, title: str, seconds_shown: float) -> Figure:
    x0 = [theta0, 0.0, 0.0, 0.0]
    lin = simulate_linear(x0, DEFAULT_DESIGN)
    non = simulate_nonlinear(x0, DEFAULT_DESIGN)
    fig = Figure(figsize=(10, 6.5), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2)
    for column, (resp, name) in enumerate(((lin, "(a) Linear simulation"), (non, "(b) Nonlinear simulation"))):
        _draw_response(axes[:, column], resp, name, seconds_shown)
    fig.suptitle(f"{title}: response to $\\theta(0) = {theta0:g}$ rad "
                 f"(R = {DEFAULT_DESIGN.R:g}, $\\theta$ output, {DEFAULT_DESIGN.saturation_nm:g} N m limit)")
    return fig


def _draw_response(axes, resp: Response, name: str, seconds_shown: float) -> None:
    shown = resp.t_s <= seconds_shown + 1e-12
    t = resp.t_s[shown]
    top, bottom = axes
    top.plot(t, resp.theta[shown], label=r"stance leg $\theta$")
    top.plot(t, resp.phi[shown], label=r"swing leg $\phi$")
    top.set_ylabel("angle (rad)")
    top.set_xlabel("time t (s)")
    top.legend(loc="upper right")
    top.grid(True, alpha=0.3)
    bottom.plot(t, resp.torque_command_nm[shown], label="commanded $T = -Kx$")
    if not np.array_equal(resp.torque_applied_nm, resp.torque_command_nm):
        bottom.plot(t, resp.torque_applied_nm[shown], "--", label="applied (saturated)")
    bottom.axhline(resp.saturation_nm, color="0.5", lw=0.8, ls=":")
    bottom.axhline(-resp.saturation_nm, color="0.5", lw=0.8, ls=":")
    bottom.set_ylabel("hip torque T (N m)")
    bottom.set_xlabel("time t (s)")
    bottom.legend(loc="upper right")
    bottom.grid(True, alpha=0.3)
    if resp.fall_time_s is not None:
        top.set_title(f"{name}\nfalls at t = {resp.fall_time_s:.2f} s "
                      f"($|\\theta| > {DEFAULT_CRITERION.fall_angle_rad:g}$ rad)")
        # The command runs away as the robot falls; keep the saturated torque readable.
        bottom.set_ylim(-4.0 * resp.saturation_nm, 4.0 * resp.saturation_nm)
    else:
        top.set_title(f"{name}\nbalances; peak commanded torque {resp.peak_torque_nm:.3f} N m")


def _star_label(state: str, offset: bool) -> str:
    sym = _SYMBOL[state]
    name = f"\\delta{sym}^*" if offset else f"{sym}^*"
    return f"${name}$ ({STATE_UNITS[state]})"


class _Sweeps:
    """Lazily computed, shared sweep results (fig4 and B-5 share theta*(R), and so on)."""

    def __init__(self, settings: FigureSettings) -> None:
        self.s = settings
        self._cache: dict[tuple, np.ndarray] = {}

    def vs_R(self, state: str, offset: bool) -> np.ndarray:
        key = ("R", state, offset)
        if key not in self._cache:
            fn = max_measurement_offset if offset else max_initial_condition
            self._cache[key] = fn(state, np.array(self.s.R_values), tol=self.s.tol_rad,
                                  criterion=self.s.criterion)
        return self._cache[key]

    def vs_mass(self, state: str, offset: bool, R, output: str = "theta") -> np.ndarray:
        R = np.atleast_1d(np.asarray(R, dtype=float))
        key = ("m", state, offset, tuple(R), output)
        if key not in self._cache:
            fn = max_measurement_offset if offset else max_initial_condition
            self._cache[key] = fn(state, R[:, None], output=output,
                                  foot_mass_kg=np.array(self.s.foot_masses_kg)[None, :],
                                  tol=self.s.tol_rad, criterion=self.s.criterion)
        return self._cache[key]


def _log_R_axes(ax, ylabel: str) -> None:
    ax.set_xscale("log")
    ax.set_xlabel(r"control-effort weight R (rad$^2$ / (N m)$^2$)")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)


def _fig_star_vs_R(sweeps: _Sweeps, state: str, offset: bool, title: str) -> Figure:
    fig = Figure(figsize=(7, 4.5), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.plot(sweeps.s.R_values, sweeps.vs_R(state, offset), "o-")
    _log_R_axes(ax, _star_label(state, offset))
    ax.set_title(title)
    return fig


def _fig_four_stars_vs_R(sweeps: _Sweeps, offset: bool, title: str) -> Figure:
    fig = Figure(figsize=(10, 7), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2)
    order = ("theta", "theta_dot", "phi", "phi_dot")  # the paper's panel order (a)-(d)
    for ax, state, letter in zip(axes.ravel(), order, "abcd", strict=True):
        ax.plot(sweeps.s.R_values, sweeps.vs_R(state, offset), "o-")
        _log_R_axes(ax, _star_label(state, offset))
        ax.set_title(f"({letter}) effect of R on {_star_label(state, offset).split(' (')[0]}")
    fig.suptitle(title)
    return fig


def _fig_damping(settings: FigureSettings) -> Figure:
    R = np.logspace(np.log10(min(settings.R_values)), np.log10(max(settings.R_values)), 200)
    pairs = eigenvalue_pairs(closed_loop_eigenvalues(R))
    fig = Figure(figsize=(10, 4.5), dpi=100, layout="constrained")
    axes = fig.subplots(1, 2)
    for k, (ax, name) in enumerate(zip(axes, ("(a) first (fast) pair", "(b) second (slow) pair"), strict=True)):
        ax.plot(R, pairs[:, k].real)
        _log_R_axes(ax, "real part of the eigenvalue pair (1/s)")
        ax.set_title(f"{name}\nimaginary part {pairs[0, k].imag:.3f} to {pairs[-1, k].imag:.3f} rad/s")
    fig.suptitle("Figure B-4: closed-loop eigenvalues of A - BK vs R ($\\theta$ output)")
    return fig


def _fig_b7(sweeps: _Sweeps) -> Figure:
    m = np.array(sweeps.s.foot_masses_kg)
    fig = Figure(figsize=(13, 4.5), dpi=100, layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, state, letter in zip(axes[:2], ("theta", "phi"), "ab", strict=True):
        ax.plot(m, sweeps.vs_mass(state, False, 0.03)[0], "o-")
        ax.set_title(f"({letter}) effect of $\\delta m_2$ on {_star_label(state, False).split(' (')[0]}, R = 0.03")
        ax.set_ylabel(_star_label(state, False))
    grid = sweeps.vs_mass("theta", False, sweeps.s.R_for_mass_curves)
    for R, row in zip(sweeps.s.R_for_mass_curves, grid, strict=True):
        axes[2].plot(m, row, "o-", label=f"R = {R:g}")
    axes[2].legend()
    axes[2].set_title(r"(c) effect of $\delta m_2$ and R on $\theta^*$")
    axes[2].set_ylabel(_star_label("theta", False))
    for ax in axes:
        ax.set_xlabel(r"mass added at the swing foot $\delta m_2$ (kg)")
        ax.axvline(PAPER_FINAL_DESIGN.foot_mass_kg, color="0.5", lw=0.8, ls=":")
        ax.grid(True, alpha=0.3)
    fig.suptitle("Figure B-7: basin of attraction vs added foot mass ($\\theta$ output)")
    return fig


def _fig_b8(sweeps: _Sweeps) -> Figure:
    m = np.array(sweeps.s.foot_masses_kg)
    fig = Figure(figsize=(10, 7), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2)
    final = PAPER_FINAL_DESIGN
    for ax, state, letter in zip(axes.ravel(), ("theta", "phi", "theta_dot", "phi_dot"), "abcd", strict=True):
        ax.plot(m, sweeps.vs_mass(state, True, DEFAULT_DESIGN.R)[0], "o-",
                label=f"$\\theta$ output, R = {DEFAULT_DESIGN.R:g}")
        ax.plot(m, sweeps.vs_mass(state, True, final.R, final.output)[0], "s--",
                label=f"centre-of-mass output, R = {final.R:g}")
        ax.axvline(final.foot_mass_kg, color="0.5", lw=0.8, ls=":")
        ax.set_xlabel(r"mass added at the swing foot $\delta m_2$ (kg)")
        ax.set_ylabel(_star_label(state, True))
        ax.set_title(f"({letter}) effect of $\\delta m_2$ on {_star_label(state, True).split(' (')[0]}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle("Figure B-8: robustness to constant measurement offsets vs added foot mass")
    return fig


def figure_builders(settings: FigureSettings = DEFAULT_SETTINGS) -> dict[str, Callable[[], Figure]]:
    """Figure name -> function building it (the sweeps are shared between figures)."""
    sweeps = _Sweeps(settings)
    return {
        "fig3": lambda: _response_figure(0.04, "Figure 3", 10.0),
        "figB-1": lambda: _response_figure(0.02, "Figure B-1", 10.0),
        "figB-2": lambda: _response_figure(0.03, "Figure B-2", 10.0),
        "figB-3": lambda: _response_figure(0.03, "Figure B-3", settings.criterion.horizon_s),
        "fig4": lambda: _fig_star_vs_R(sweeps, "theta", False,
                                       r"Figure 4: largest initial stance angle $\theta^*$ in the basin vs R"),
        "fig5": lambda: _fig_star_vs_R(sweeps, "theta", True,
                                       r"Figure 5: largest constant stance-angle offset $\delta\theta^*$ vs R"),
        "figB-4": lambda: _fig_damping(settings),
        "figB-5": lambda: _fig_four_stars_vs_R(sweeps, False, "Figure B-5: basin of attraction vs R"),
        "figB-6": lambda: _fig_four_stars_vs_R(sweeps, True,
                                               "Figure B-6: robustness to constant measurement offsets vs R"),
        "figB-7": lambda: _fig_b7(sweeps),
        "figB-8": lambda: _fig_b8(sweeps),
    }


def save_png(fig: Figure, path: Path, *, force: bool = False) -> None:
    """Write ``fig`` to ``path`` atomically (temporary file + rename); refuse to overwrite."""
    path = Path(path)
    if path.exists() and not force:
        raise OutputExistsError(f"output {path} already exists")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format="png", metadata=_PNG_METADATA)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_paper_figures(
    out_dir: str | os.PathLike,
    *,
    settings: FigureSettings = DEFAULT_SETTINGS,
    force: bool = False,
    only: Iterable[str] | None = None,
    progress: Progress | None = None,
) -> list[Path]:
    """Compute and write the figures as ``out_dir/<name>.png``; returns the paths written.

    Parameters
    ----------
    out_dir : path
        Created if missing.
    settings : FigureSettings
        Sweep grids (:data:`QUICK_SETTINGS` for a coarse, fast version).
    force : bool
        Overwrite existing PNGs (otherwise an existing one is an error, checked before any work).
    only : iterable of str, optional
        Subset of figure names (default: all, see the module docstring).
    progress : callable, optional
        ``progress(iterable, total, label)`` wrapper around the figure loop.
    """
    builders = figure_builders(settings)
    names = list(builders) if only is None else list(only)
    unknown = [n for n in names if n not in builders]
    if unknown:
        raise ValueError(f"unknown figure(s) {', '.join(unknown)}; expected some of {', '.join(builders)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    targets = [out / f"{name}.png" for name in names]
    existing = [p.name for p in targets if p.exists()]
    if existing and not force:
        shown = ", ".join(existing[:3]) + (f" and {len(existing) - 3} more" if len(existing) > 3 else "")
        raise OutputExistsError(f"{shown} already exist in {out}")
    loop: Iterable[str] = names if progress is None else progress(names, len(names), "figures")
    for name in loop:
        save_png(builders[name](), out / f"{name}.png", force=True)
    return targets


__all__ = [
    "DEFAULT_SETTINGS",
    "QUICK_SETTINGS",
    "FigureSettings",
    "figure_builders",
    "save_png",
    "write_paper_figures",
]
