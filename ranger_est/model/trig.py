"""Sine and cosine together, branch-free, for the plant kernels' vectorized lane loops.

:func:`sincos` is fdlibm's ``__kernel_sin`` / ``__kernel_cos`` on [-pi/4, pi/4] after a three-part
Cody-Waite reduction by pi/2 (FreeBSD msun, ``k_sin.c``, ``k_cos.c``, ``e_rem_pio2.c``), with the
quadrant chosen by selects instead of branches, so LLVM vectorizes a loop that calls it; within
1 ulp of libm for |x| < 1e5 rad (tested). It is :func:`ranger_est.jit.inline` (compiled with its
caller's options).
"""

from __future__ import annotations

import numpy as np

from ..jit import inline

# fdlibm's minimax coefficients on [-pi/4, pi/4] and the three-part split of pi/2.
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_PIO2_1, _PIO2_2, _PIO2_2T = 1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624879595063154e-21
_INV_PIO2 = 6.36619772367581382433e-01


@inline
def sincos(x):
    """(sin x, cos x) without branches, within 1 ulp of libm for |x| < 1e5 rad."""
    k = np.rint(x * _INV_PIO2)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_2T  # x - k pi/2 to ~1e-19 absolute
    z = r * r
    s = r + z * r * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
    q = np.int64(k) & 3
    sin_x = s if (q & 1) == 0 else c
    cos_x = c if (q & 1) == 0 else s
    sin_x = -sin_x if (q & 2) != 0 else sin_x
    cos_x = -cos_x if ((q + 1) & 2) != 0 else cos_x
    return sin_x, cos_x
