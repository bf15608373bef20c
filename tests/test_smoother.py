"""The RTS smoother against independent answers: filterpy's rts_smoother on linear models, a
batch least-squares solution over all states, a dense hand-written extended RTS on a nonlinear
pendulum; chunked (spooled) records equal the in-memory pass bit for bit; resets split intervals."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from ranger_est.errors import ParameterError
from ranger_est.fusion.smoother import (
    SmoothingLayout,
    TransitionRecorder,
    TransitionRecords,
    empty_records,
    smooth,
)


def linear_system(rng, n, m):
    """A stable random F with an (m, m) block and identity beyond it, Q, H (2 x n), R."""
    F = np.eye(n)
    block = rng.normal(0.0, 0.3, (m, m)) + 0.9 * np.eye(m)
    F[:m, :m] = block / max(1.0, np.max(np.abs(np.linalg.eigvals(block))) / 0.98)
    A = rng.normal(size=(n, n))
    Q = 0.01 * (A @ A.T) / n + 1e-4 * np.eye(n)
    H = rng.normal(size=(2, n))
    R = np.diag([0.05, 0.2])
    return F, Q, H, R


def filterpy_run(F, Q, H, R, zs, x0, P0, reset_at=()):
    """filterpy's KalmanFilter over zs; at each tick in reset_at the filter restarts from (x0, P0)."""
    n = len(x0)
    kf = KalmanFilter(dim_x=n, dim_z=H.shape[0])
    kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
    rec = empty_records(len(zs), n, n)
    for k, z in enumerate(zs):
        if k == 0 or k in reset_at:
            kf.x, kf.P = x0.copy(), P0.copy()
            rec.link[k] = False
        else:
            kf.predict()
            rec.link[k] = True
        rec.x_prior[k], rec.P_prior[k], rec.F[k] = kf.x, kf.P, F
        kf.update(z)
        rec.x_post[k], rec.P_post[k] = kf.x, kf.P
    return rec


def simulate(rng, F, Q, H, R, ticks, x0):
    x = x0.copy()
    xs, zs = [], []
    for _ in range(ticks):
        x = F @ x + rng.multivariate_normal(np.zeros(len(x)), Q)
        xs.append(x)
        zs.append(H @ x + rng.multivariate_normal(np.zeros(H.shape[0]), R))
    return np.array(xs), np.array(zs)


def block_records(rec: TransitionRecords, m: int) -> TransitionRecords:
    return rec._replace(F=np.ascontiguousarray(rec.F[:, :m, :m]))


@pytest.mark.parametrize("n, m", [(4, 4), (6, 3)])
def test_linear_equals_filterpy_rts(n, m):
    rng = np.random.default_rng(n * 10 + m)
    F, Q, H, R = linear_system(rng, n, m)
    x0, P0 = np.zeros(n), np.eye(n)
    _, zs = simulate(rng, F, Q, H, R, 200, x0)
    rec = filterpy_run(F, Q, H, R, zs, x0, P0)
    ours = smooth(block_records(rec, m))
    kf = KalmanFilter(dim_x=n, dim_z=2)
    ref_x, ref_P, _, _ = kf.rts_smoother(rec.x_post, rec.P_post, [F] * len(zs), [Q] * len(zs))
    np.testing.assert_allclose(ours.x, ref_x, rtol=0, atol=1e-11)
    np.testing.assert_allclose(ours.P, ref_P, rtol=0, atol=1e-12)
    assert ours.prior_not_positive_definite == 0
    # The last tick of the run is the filter's own answer; earlier ones are tighter.
    np.testing.assert_array_equal(ours.x[-1], rec.x_post[-1])
    assert np.all(np.trace(ours.P[:-1], axis1=1, axis2=2) < np.trace(rec.P_post[:-1], axis1=1, axis2=2))


def test_a_reset_splits_the_run_into_intervals_smoothed_separately():
    rng = np.random.default_rng(3)
    n = 3
    F, Q, H, R = linear_system(rng, n, n)
    x0, P0 = np.zeros(n), 2.0 * np.eye(n)
    _, zs = simulate(rng, F, Q, H, R, 120, x0)
    rec = filterpy_run(F, Q, H, R, zs, x0, P0, reset_at=(50, 51, 90))
    ours = smooth(rec)
    kf = KalmanFilter(dim_x=n, dim_z=2)
    for a, b in ((0, 50), (50, 51), (51, 90), (90, 120)):
        ref_x, ref_P, _, _ = kf.rts_smoother(rec.x_post[a:b], rec.P_post[a:b], [F] * (b - a), [Q] * (b - a))
        np.testing.assert_allclose(ours.x[a:b], ref_x, rtol=0, atol=1e-11)
        np.testing.assert_allclose(ours.P[a:b], ref_P, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ours.x[b - 1], rec.x_post[b - 1])


def test_smoothed_mean_equals_batch_least_squares_over_all_states():
    """For a linear-Gaussian model the smoothed means minimise one quadratic over every state at
    once (prior, dynamics and measurements weighted by their inverse covariances): solved here as
    one dense normal equation, no recursion."""
    rng = np.random.default_rng(7)
    n, T = 2, 40
    F, Q, H, R = linear_system(rng, n, n)
    H = H[:1]
    R = R[:1, :1]
    x0, P0 = np.array([0.5, -0.2]), 0.5 * np.eye(n)
    _, zs = simulate(rng, F, Q, H, R, T, x0)
    ours = smooth(filterpy_run(F, Q, H, R, zs, x0, P0))
    N = n * T
    A = np.zeros((N, N))
    b = np.zeros(N)
    Pi, Qi, Ri = np.linalg.inv(P0), np.linalg.inv(Q), np.linalg.inv(R)
    A[:n, :n] += Pi
    b[:n] += Pi @ x0
    for k in range(T):
        s = slice(n * k, n * k + n)
        A[s, s] += H.T @ Ri @ H
        b[s] += H.T @ Ri @ zs[k]
        if k:
            p = slice(n * (k - 1), n * k)
            # (x_k - F x_{k-1})^T Q^-1 (x_k - F x_{k-1})
            A[s, s] += Qi
            A[p, p] += F.T @ Qi @ F
            A[s, p] -= Qi @ F
            A[p, s] -= F.T @ Qi
    batch = np.linalg.solve(A, b).reshape(T, n)
    np.testing.assert_allclose(ours.x, batch, rtol=0, atol=1e-10)
    # Marginal covariances: the diagonal blocks of the inverse information matrix.
    cov = np.linalg.inv(A)
    for k in (0, T // 2, T - 1):
        np.testing.assert_allclose(ours.P[k], cov[n * k:n * k + n, n * k:n * k + n], rtol=1e-8, atol=1e-12)


def pendulum_ekf(rng, ticks, dt=0.01):
    """A damped pendulum (angle, rate), sin nonlinearity, angle measured: truth and EKF records."""
    g_l, damp = 9.81, 0.3
    q = 0.05

    def f(x):
        return np.array([x[0] + dt * x[1], x[1] + dt * (-g_l * np.sin(x[0]) - damp * x[1])])

    def jac(x):
        return np.array([[1.0, dt], [-dt * g_l * np.cos(x[0]), 1.0 - dt * damp]])

    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    r = 0.05**2
    x_true = np.array([1.2, 0.0])
    truth, rec = [], empty_records(ticks, 2, 2)
    x, P = np.array([1.0, 0.0]), np.diag([0.1, 0.5])
    for k in range(ticks):
        if k:
            x_true = f(x_true) + rng.multivariate_normal(np.zeros(2), Q)
            Fk = jac(x)
            x, P = f(x), Fk @ P @ Fk.T + Q
            rec.link[k], rec.F[k] = True, Fk
        else:
            rec.F[k] = np.eye(2)
        truth.append(x_true)
        rec.x_prior[k], rec.P_prior[k] = x, P
        z = x_true[0] + rng.normal(0.0, np.sqrt(r))
        Hk = np.array([1.0, 0.0])
        s = Hk @ P @ Hk + r
        K = P @ Hk / s
        x = x + K * (z - x[0])
        P = (np.eye(2) - np.outer(K, Hk)) @ P @ (np.eye(2) - np.outer(K, Hk)).T + r * np.outer(K, K)
        rec.x_post[k], rec.P_post[k] = x, P
    return np.array(truth), rec


def dense_extended_rts(rec: TransitionRecords):
    """The extended RTS written plainly with numpy's solve, for comparison."""
    xs, Ps = rec.x_post.copy(), rec.P_post.copy()
    for k in range(len(xs) - 2, -1, -1):
        if not rec.link[k + 1]:
            continue
        C = np.linalg.solve(rec.P_prior[k + 1], rec.F[k + 1] @ rec.P_post[k]).T
        xs[k] = rec.x_post[k] + C @ (xs[k + 1] - rec.x_prior[k + 1])
        Ps[k] = rec.P_post[k] + C @ (Ps[k + 1] - rec.P_prior[k + 1]) @ C.T
    return xs, Ps


def test_nonlinear_pendulum_equals_dense_extended_rts_and_beats_the_filter():
    rng = np.random.default_rng(11)
    truth, rec = pendulum_ekf(rng, 3000)
    ours = smooth(rec)
    xs, Ps = dense_extended_rts(rec)
    np.testing.assert_allclose(ours.x, xs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours.P, Ps, rtol=0, atol=1e-14)
    settle = slice(200, None)
    filtered = np.sqrt(np.mean((rec.x_post[settle, 0] - truth[settle, 0]) ** 2))
    smoothed = np.sqrt(np.mean((ours.x[settle, 0] - truth[settle, 0]) ** 2))
    assert smoothed < 0.8 * filtered


@pytest.mark.parametrize("spool", [True, False])
def test_chunked_backward_pass_equals_the_whole_run(spool, tmp_path):
    rng = np.random.default_rng(5)
    n, m = 5, 2
    F, Q, H, R = linear_system(rng, n, m)
    _, zs = simulate(rng, F, Q, H, R, 103, np.zeros(n))
    rec = block_records(filterpy_run(F, Q, H, R, zs, np.zeros(n), np.eye(n), reset_at=(40,)), m)
    for P in (rec.P_prior, rec.P_post):  # spooled as upper triangles: exactly symmetric
        P[:] = 0.5 * (P + P.transpose(0, 2, 1))
    whole = smooth(rec)
    recorder = TransitionRecorder(n, m, chunk_ticks=10, spool=spool, directory=tmp_path)
    with recorder:
        for k in range(len(zs)):
            i = recorder.count
            for name in TransitionRecords._fields:
                getattr(recorder.chunk, name)[i] = getattr(rec, name)[k]
            recorder.advance()
        xs = np.empty_like(whole.x)
        Ps = np.empty_like(whole.P)
        starts = []
        for start, chunk, cx, cP, failures in recorder.smoothed_chunks():
            starts.append(start)
            np.testing.assert_array_equal(chunk.x_post, rec.x_post[start:start + len(cx)])
            xs[start:start + len(cx)] = cx
            Ps[start:start + len(cx)] = cP
            assert failures == 0
        if spool:
            assert len(list(tmp_path.iterdir())) == 0  # an unnamed temporary file
    assert starts == list(range(100, -1, -10))
    np.testing.assert_array_equal(xs, whole.x)
    np.testing.assert_array_equal(Ps, whole.P)
    assert recorder.bytes_per_tick == 8 * (1 + 2 * n + n * (n + 1) + m * m)


def test_a_prior_that_is_not_positive_definite_ends_the_interval():
    rng = np.random.default_rng(2)
    n = 2
    F, Q, H, R = linear_system(rng, n, n)
    _, zs = simulate(rng, F, Q, H, R, 20, np.zeros(n))
    rec = filterpy_run(F, Q, H, R, zs, np.zeros(n), np.eye(n))
    rec.P_prior[10] = -np.eye(n)
    out = smooth(rec)
    assert out.prior_not_positive_definite == 1
    np.testing.assert_array_equal(out.x[9], rec.x_post[9])


def test_layout_checked():
    fields = (("theta", 0), ("theta_dot", 1), ("phi", 2), ("phi_dot", 3))
    assert SmoothingLayout(4, 4, fields).covariance_states == [0, 1, 2, 3]
    with pytest.raises(ParameterError, match="lacks the state"):
        SmoothingLayout(4, 4, fields[:3])
    with pytest.raises(ParameterError, match="n_block"):
        SmoothingLayout(4, 5, fields)
    with pytest.raises(ParameterError, match="out of range"):
        SmoothingLayout(3, 3, fields)
