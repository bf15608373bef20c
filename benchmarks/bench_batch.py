"""Batch closed-loop engine vs a loop of ``solve_ivp`` calls (issue 2).

* trials/s of 30 s closed-loop nonlinear trials at dt = 1 ms (a mix of balancing and falling
  trials, theta(0) spread over 0 ... 0.06 rad as in a basin search), numba engine and (full mode)
  numpy engine, against ``simulate_nonlinear`` (DOP853, rtol 1e-10, atol 1e-12, terminal fall event,
  the library's right-hand side) on an evenly spaced subset of the same trials. Target >= 100x.
* the theta*(R) sweep of Figure 4 (20 values of R, bisection to 1e-4 rad) in R values/s, against
  the same bracketing and bisection done trial by trial with ``simulate_nonlinear``.
  Target: the whole sweep in under 10 s on 2 cores.

The numba compile (or cache load) happens before the timed runs and is reported in the notes.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

from ranger_est.control import DEFAULT_DESIGN
from ranger_est.model import RobotParameters
from ranger_est.sim import batch as batch_module
from ranger_est.sim import simulate_batch, simulate_nonlinear
from ranger_est.sim.analyses import max_initial_condition

P = RobotParameters()
K = DEFAULT_DESIGN.gain(P)
R_SWEEP = np.logspace(-3, 1, 20)


def _trials(n: int) -> np.ndarray:
    x0 = np.zeros((n, 4))
    x0[:, 0] = np.linspace(0.0, 0.06, n)
    return x0


def _warm_up() -> str:
    """Compile or load the kernels; say which and how long it took."""
    t0 = time.perf_counter()
    simulate_batch(np.zeros((1, 4)), K)
    elapsed = time.perf_counter() - t0
    stats = batch_module._run_numba.stats
    how = "compiled" if stats.cache_misses else "loaded from cache"
    return f"kernels {how} in {elapsed:.2f} s before timing"


def _cold_compile_seconds() -> float:
    """Compile time in a fresh process with an empty numba cache."""
    code = (
        "import time, numpy as np\n"
        "from ranger_est.sim import simulate_batch\n"
        "t = time.perf_counter(); simulate_batch(np.zeros((1, 4)), np.zeros(4)); "
        "print(time.perf_counter() - t)\n"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def _peer_rate(x0: np.ndarray) -> tuple[float, np.ndarray]:
    t0 = time.perf_counter()
    balanced = np.array([simulate_nonlinear(x).balanced for x in x0])
    return len(x0) / (time.perf_counter() - t0), balanced


def _scalar_peer_rate(x0: np.ndarray) -> float:
    """solve_ivp with a hand-written scalar (math module) right-hand side: the fastest plain
    solve_ivp loop we could write, same tolerances and fall event."""
    from scipy.integrate import solve_ivp

    c0, m22, lb, ga, gb = batch_module.plant_coefficients(P)
    k0, k1, k2, k3 = K

    def rhs(t, x):
        th, thd, ph, phd = x
        u = min(5.0, max(-5.0, -(k0 * th + k1 * thd + k2 * ph + k3 * phd)))
        s_ph, c_ph = math.sin(ph), math.cos(ph)
        g_in = gb * math.sin(th + ph)
        m11, m12 = c0 - 2.0 * lb * c_ph, m22 - lb * c_ph
        r1 = -lb * s_ph * (2.0 * thd * phd + phd * phd) + ga * math.sin(th) - g_in
        r2 = u + lb * s_ph * thd * thd - g_in
        det = m11 * m22 - m12 * m12
        return [thd, (m22 * r1 - m12 * r2) / det, phd, (m11 * r2 - m12 * r1) / det]

    def fall(t, x):
        return 0.5 - abs(x[0])

    fall.terminal = True
    t0 = time.perf_counter()
    for x in x0:
        solve_ivp(rhs, (0.0, 30.0), x, method="DOP853", rtol=1e-10, atol=1e-12, events=fall)
    return len(x0) / (time.perf_counter() - t0)


def bench_trials(quick: bool) -> list[dict]:
    warm = _warm_up()
    n = 512 if quick else 4096
    n_peer = 8 if quick else 48
    x0 = _trials(n)
    t0 = time.perf_counter()
    result = simulate_batch(x0, K)
    ours = n / (time.perf_counter() - t0)
    subset = np.linspace(0, n - 1, n_peer).round().astype(int)
    peer, peer_balanced = _peer_rate(x0[subset])
    agree = int(np.sum(peer_balanced == result.balanced[subset]))
    notes = (f"{n} trials ({result.balanced.mean():.0%} balance), {numba.get_num_threads()} threads; "
             f"peer on {n_peer} of them, verdicts agree on {agree}/{n_peer}; {warm}")
    if not quick:
        scalar = _scalar_peer_rate(x0[subset])
        notes += (f"; cold compile {_cold_compile_seconds():.1f} s (empty cache, cache=True keeps it once)"
                  f"; vs a scalar math-module RHS in solve_ivp ({scalar:.3g} trials/s): ratio {ours / scalar:.0f}")
    rows = [dict(name="batch trials 30 s @1 ms (numba)", unit="trials/s", ours=ours, peer=peer,
                 peer_name="solve_ivp loop (DOP853 1e-10)", notes=notes + "; target ratio >= 100")]
    if not quick:
        n_np = 256
        x_np = _trials(n_np)
        t0 = time.perf_counter()
        simulate_batch(x_np, K, engine="numpy")
        rows.append(dict(name="batch trials 30 s @1 ms (numpy)", unit="trials/s",
                         ours=n_np / (time.perf_counter() - t0), peer=peer,
                         peer_name="solve_ivp loop (DOP853 1e-10)",
                         notes=f"{n_np} trials, plain numpy vectorized over the running trials"))
    return rows


def _serial_theta_star(R: float, tol: float = 1e-4) -> float:
    """The bracketing and bisection of analyses.boundary_search, one solve_ivp trial at a time."""
    design = DEFAULT_DESIGN.__class__(R=R)
    lo, hi = 0.0, 0.02
    while simulate_nonlinear([hi, 0, 0, 0], design).balanced:
        lo, hi = hi, 2.0 * hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if simulate_nonlinear([mid, 0, 0, 0], design).balanced:
            lo = mid
        else:
            hi = mid
    return lo


def bench_sweep(quick: bool) -> list[dict]:
    _warm_up()
    t0 = time.perf_counter()
    theta_star = max_initial_condition("theta", R_SWEEP, tol=1e-4)
    sweep_s = time.perf_counter() - t0
    picks = [10] if quick else [0, 10, 19]
    t0 = time.perf_counter()
    serial = [_serial_theta_star(float(R_SWEEP[i])) for i in picks]
    peer = len(picks) / (time.perf_counter() - t0)
    gap = max(abs(s - theta_star[i]) for s, i in zip(serial, picks, strict=True))
    return [dict(
        name="theta*(R) sweep, 20 R, tol 1e-4 rad", unit="R values/s", ours=len(R_SWEEP) / sweep_s,
        peer=peer, peer_name="serial solve_ivp bisection",
        notes=(f"whole sweep {sweep_s:.2f} s on {numba.get_num_threads()} threads (target < 10 s); "
               f"peer on {len(picks)} R value(s), theta* differs by {gap:.1e} rad "
               f"(<= {math.ceil(gap / 1e-4)} x tol)"),
    )]


BENCHMARKS = [bench_trials, bench_sweep]
