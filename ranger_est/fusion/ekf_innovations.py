"""The EKF's innovations of a tick, for consistency checks without truth (``docs/fusion.md``).

For the rows the gate accepted, on the prior (before the update):

* innovation ``nu_i = y_i - h_i`` and its variance ``S_ii = H_i P H_i^T + r_i``;
* ``NIS = nu^T S^-1 nu`` with the joint ``S = H P H^T + R`` of the accepted rows (R diagonal),
  through the Cholesky factor of S (no inverse).

They go to the tail of the filter's output row (:data:`.ekf_memory.O_INNOVATIONS`, the order of
:data:`.base.INNOVATION_FIELDS`: innovation and variance per row, then NIS), NaN for a row not
used and NIS NaN when no row was. Both backends call :func:`write_innovations`; the filterpy
path is tested against filterpy's own ``y`` and ``S``.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

# Modules, not their constants, so that the compiled cache is stamped with them (``jit.kernel``
# follows imported modules and functions; an int imported by name carries no module).
from . import ekf_memory as mem
from . import ekf_models as models


@register_jitable
def clear_innovations(out):
    """No row used this tick: the innovation columns of the output row are NaN."""
    for c in range(2 * models.N_ROWS + 1):
        out[mem.O_INNOVATIONS + c] = math.nan


@register_jitable
def write_innovations(out, P, H, r, y, h, active, S, v):
    """Innovation columns of the output row for the accepted rows ``active`` (module docstring).

    ``S`` (N_ROWS, N_ROWS) and ``v`` (N_ROWS,) are scratch, indexed by row: the joint innovation
    covariance of the used rows (then its Cholesky factor) and the whitened innovation; rows not
    used are skipped throughout, so no compaction is needed.
    """
    clear_innovations(out)
    used = 0
    for a in range(models.N_ROWS):
        if not active[a]:
            continue
        used += 1
        ha = H[a]
        # Row a of S = H P H^T + R against the used rows b <= a (lower triangle).
        for b in range(a + 1):
            if not active[b]:
                continue
            hb = H[b]
            acc = 0.0
            for p in range(models.N_STATE):
                if ha[p] == 0.0:
                    continue
                t = 0.0
                for q in range(models.N_STATE):
                    t += P[p, q] * hb[q]
                acc += ha[p] * t
            S[a, b] = acc + (r[a] if a == b else 0.0)
        out[mem.O_INNOVATIONS + 2 * a] = y[a] - h[a]
        out[mem.O_INNOVATIONS + 2 * a + 1] = S[a, a]
    if used == 0:
        return
    # Cholesky S = L L^T in place over the used rows, then NIS = |L^-1 nu|^2.
    for a in range(models.N_ROWS):
        if not active[a]:
            continue
        for b in range(a + 1):
            if not active[b]:
                continue
            s = S[a, b]
            for q in range(b):
                if active[q]:
                    s -= S[a, q] * S[b, q]
            if a == b:
                if not s > 0.0:
                    return
                S[a, a] = math.sqrt(s)
            else:
                S[a, b] = s / S[b, b]
    nis = 0.0
    for a in range(models.N_ROWS):
        if not active[a]:
            continue
        s = y[a] - h[a]
        for q in range(a):
            if active[q]:
                s -= S[a, q] * v[q]
        v[a] = s / S[a, a]
        nis += v[a] * v[a]
    out[mem.O_INNOVATIONS + 2 * models.N_ROWS] = nis
