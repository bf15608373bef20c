"""The paper's tuning analyses (Section 4.4-4.5): damping, basin of attraction, robustness.

* **Damping** (4.4.1, Figure B-4): eigenvalues of the linearized closed loop A - B K as R varies.
* **Basin of attraction** (4.4.2, Figures 4, B-5, B-7): for one state s, the largest initial value
  s* such that x(0) = s* e_s balances, all other states zero.
* **Robustness** (4.4.3, Figures 5, B-6, B-8): the largest constant measurement offset delta* on
  one state such that the robot starting at rest, x(0) = 0, balances under T = -K (x + delta* e_s).

"Balances" is :class:`ranger_est.sim.BalanceCriterion` (|theta| < 0.5 rad for 30 s by default).
The closed loop is odd-symmetric (f(-x, -T) = -f(x, T), symmetric saturation), so only positive
values are searched. s* is found by bracketing (doubling from a starting guess) and bisection, every
design of a sweep advancing together: each round is one call of the batch engine with one trial
per unfinished design, so a sweep over R (and foot mass) costs as many batch calls as one search.
The search assumes the balancing values along the ray form an interval [0, s*); it returns the
largest value it verified to balance, within ``tol`` of the first fall above it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import replace

import numpy as np

from ..control.lqr import DEFAULT_DESIGN, BalanceDesign
from ..errors import ParameterError
from ..model.parameters import TABLE1_ROBOT, RobotParameters
from .batch import DEFAULT_CRITERION, BalanceCriterion, simulate_batch

#: State names, in the order of x = [theta, theta_dot, phi, phi_dot].
STATES = ("theta", "theta_dot", "phi", "phi_dot")
#: Unit of each state (and of its offset).
STATE_UNITS = {"theta": "rad", "theta_dot": "rad/s", "phi": "rad", "phi_dot": "rad/s"}
#: Kinds of search: initial condition (basin) or measurement offset (robustness).
SEARCH_KINDS = ("initial", "offset")

# First guesses for the bracket (state units): near the values found at R = 0.03; the search
# doubles past them when they balance, so they only set the number of rounds.
_START = {"theta": 0.02, "theta_dot": 0.05, "phi": 0.1, "phi_dot": 0.5}
# Largest value tried (state units); when it still balances the result is inf. For theta it is
# twice the fall angle (an initial theta beyond the fall angle is a fall by definition); the others
# are assumptions, far outside any basin measured here.
_CAP = {"theta_dot": 20.0, "phi": math.pi, "phi_dot": 100.0}


def _cap(state: str, criterion: BalanceCriterion) -> float:
    return 2.0 * criterion.fall_angle_rad if state == "theta" else _CAP[state]

Progress = Callable[[Iterable[int], int, str], Iterator[int]]


def designs_for(
    R,
    *,
    output: str = "theta",
    foot_mass_kg=0.0,
    base: BalanceDesign = DEFAULT_DESIGN,
) -> list[BalanceDesign]:
    """One design per entry of ``R`` and ``foot_mass_kg`` broadcast together (flattened, C order)."""
    R_arr, m_arr = np.broadcast_arrays(np.asarray(R, dtype=float), np.asarray(foot_mass_kg, dtype=float))
    return [
        replace(base, R=float(r), output=output, foot_mass_kg=float(m))
        for r, m in zip(R_arr.ravel(), m_arr.ravel(), strict=True)
    ]


def closed_loop_eigenvalues(
    R, *, output: str = "theta", foot_mass_kg=0.0, params: RobotParameters = TABLE1_ROBOT
) -> np.ndarray:
    """Eigenvalues of A - B K for each R (Section 4.4.1), shape ``(n, 4)`` complex, sorted.

    ``R`` and ``foot_mass_kg`` broadcast together; ``n`` is the broadcast size.
    """
    return np.array(
        [d.closed_loop_eigenvalues(params) for d in designs_for(R, output=output, foot_mass_kg=foot_mass_kg)]
    ).reshape(-1, 4)


def eigenvalue_pairs(eigenvalues: np.ndarray) -> np.ndarray:
    """Split closed-loop eigenvalues into the paper's two pairs (Figure B-4), shape ``(n, 2)``.

    Column 0 is the member with non-negative imaginary part of the faster pair (more negative
    real part), column 1 that of the slower pair. Each row of ``eigenvalues`` must hold two
    conjugate pairs; a pair that has split into two real eigenvalues is reported by the mean of
    its two members (with imaginary part 0).
    """
    ev = np.asarray(eigenvalues)
    order = np.argsort(ev.real, axis=1)
    ev = np.take_along_axis(ev, order, axis=1)
    fast = ev[:, :2]
    slow = ev[:, 2:]

    def representative(pair: np.ndarray) -> np.ndarray:
        mean_re = pair.real.mean(axis=1)
        im = np.abs(pair.imag).max(axis=1)
        complex_pair = np.abs(pair[:, 0] - np.conj(pair[:, 1])) <= 1e-9 * np.abs(pair).max(axis=1)
        return np.where(complex_pair, mean_re + 1j * im, mean_re + 0j)

    return np.stack([representative(fast), representative(slow)], axis=1)


def _state_index(state: str) -> int:
    if state not in STATES:
        raise ValueError(f"unknown state {state!r}; expected one of {', '.join(STATES)}")
    return STATES.index(state)


def boundary_search(
    designs: list[BalanceDesign],
    state: str,
    kind: str,
    *,
    params: RobotParameters = TABLE1_ROBOT,
    criterion: BalanceCriterion = DEFAULT_CRITERION,
    dt_s: float = 1e-3,
    tol: float = 1e-4,
    engine: str = "numba",
    progress: Progress | None = None,
) -> np.ndarray:
    """Largest balancing initial value (``kind="initial"``) or offset (``"offset"``) per design.

    Parameters
    ----------
    designs : list of BalanceDesign
        One search per design; all run in the same batch calls.
    state : {"theta", "theta_dot", "phi", "phi_dot"}
        Which state is displaced (or offset).
    kind : {"initial", "offset"}
    params : RobotParameters
        Robot before each design's foot mass is added.
    criterion : BalanceCriterion
        What balancing means.
    dt_s : float
        Batch-engine step, s.
    tol : float
        Bracket width at which the bisection stops, in the state's unit (rad or rad/s).
    engine : {"numba", "numpy"}
    progress : callable, optional
        ``progress(iterable, total, label)`` wrapper (e.g. ``ranger_est.cli.common.progress``)
        around the search rounds.

    Returns
    -------
    (n,) array
        s* (or delta*) in the state's unit; ``inf`` where everything up to the cap balanced.
    """
    index = _state_index(state)
    if kind not in SEARCH_KINDS:
        raise ValueError(f"unknown search kind {kind!r}; expected one of {', '.join(SEARCH_KINDS)}")
    if not (tol > 0.0):
        raise ParameterError(f"tol must be positive, got {tol!r}")
    n = len(designs)
    gains = np.array([d.gain(params) for d in designs]).reshape(n, 4)
    plants = [d.plant(params) for d in designs]
    saturation = np.array([d.saturation_nm for d in designs])
    cap = _cap(state, criterion)

    def balances(which: np.ndarray, values: np.ndarray) -> np.ndarray:
        x = np.zeros((which.size, 4))
        x[:, index] = values
        kwargs = {"x0": x} if kind == "initial" else {"x0": np.zeros_like(x), "offsets": x}
        result = simulate_batch(
            gains=gains[which], plants=[plants[i] for i in which], saturation_nm=saturation[which],
            dt_s=dt_s, criterion=criterion, engine=engine, **kwargs,
        )
        return result.balanced

    lo = np.zeros(n)
    start = min(_START[state], cap)
    hi = np.full(n, start)
    unbounded = np.zeros(n, dtype=bool)
    # Upper bounds on the rounds: doubling from start to cap, then halving cap down to tol.
    n_expand = math.ceil(math.log2(cap / start)) + 1
    n_bisect = max(1, math.ceil(math.log2(cap / tol)))
    rounds: Iterable[int] = range(n_expand + n_bisect)
    if progress is not None:
        rounds = progress(rounds, n_expand + n_bisect, f"{kind} {state}*")
    bracketed = np.zeros(n, dtype=bool)
    for _ in rounds:
        expanding = np.flatnonzero(~bracketed & ~unbounded)
        if expanding.size:
            ok = balances(expanding, hi[expanding])
            lo[expanding[ok]] = hi[expanding[ok]]
            bracketed[expanding[~ok]] = True
            grown = expanding[ok]
            unbounded[grown[hi[grown] >= cap]] = True
            hi[grown] = np.minimum(hi[grown] * 2.0, cap)
            continue
        active = np.flatnonzero(bracketed & (hi - lo > tol))
        if not active.size:
            break
        mid = 0.5 * (lo[active] + hi[active])
        ok = balances(active, mid)
        lo[active[ok]] = mid[ok]
        hi[active[~ok]] = mid[~ok]
    return np.where(unbounded, np.inf, lo)


def boundary_sweep(kind: str, state: str, R, *, output: str = "theta", foot_mass_kg=0.0,
                   **search) -> np.ndarray:
    """:func:`boundary_search` over the designs of ``R`` and ``foot_mass_kg`` (broadcast together).

    Returns the largest balancing initial value (``kind="initial"``) or measurement offset
    (``"offset"``) of ``state`` with the broadcast shape of ``R`` and ``foot_mass_kg``, in the
    state's unit; ``output`` is the LQR output of every design (:func:`designs_for`). The other
    keyword arguments are :func:`boundary_search`'s (``params``, ``criterion``, ``dt_s``, ``tol``,
    ``engine``, ``progress``).
    """
    shape = np.broadcast_shapes(np.shape(R), np.shape(foot_mass_kg))
    designs = designs_for(R, output=output, foot_mass_kg=foot_mass_kg)
    return boundary_search(designs, state, kind, **search).reshape(shape)


def max_initial_condition(state: str, R, **options) -> np.ndarray:
    """theta*, theta_dot*, phi* or phi_dot* (Section 4.4.2) for each R (and foot mass).

    ``boundary_sweep("initial", state, R, **options)``: the options are its keyword arguments.
    """
    return boundary_sweep("initial", state, R, **options)


def max_measurement_offset(state: str, R, **options) -> np.ndarray:
    """delta-theta*, delta-theta_dot*, delta-phi* or delta-phi_dot* (Section 4.4.3) per R.

    ``boundary_sweep("offset", state, R, **options)``: the options are its keyword arguments.
    """
    return boundary_sweep("offset", state, R, **options)
