"""Double-precision sine and cosine, arc tangent, arc sine and cosine and the exponential that
a compiled loop over lanes can vectorise: libm's are scalar calls, which stop LLVM's vectoriser
(numba here has no SVML, and SVML cannot ship in a GPL add-on).

Plain Python written for numba's compiler (the kernels compile these with ``inline="always"``);
without numba they run as Python, bit for bit the same (no fast-math, so no contraction to FMA).
Branch-free: every path is computed and the answer chosen with conditional expressions on
values, which LLVM turns into blends; the only calls are ``abs``, ``math.sqrt`` and
``math.copysign``, intrinsics that vectorise. No division has a zero divisor, so Python raises
nothing either. Each function is within 1 ulp of the correctly rounded result (glibc's ``math.*``
agree with ours on all but a few percent of inputs, by 1 ulp; tests/test_vecmath.py).

The algorithms are fdlibm's (Sun Microsystems, via FreeBSD msun: ``e_rem_pio2``,
``k_sin``/``k_cos``), written again without its branches.
"""

from __future__ import annotations

_ROUND = 6755399441055744.0  # 1.5 * 2**52: (v + _ROUND) - _ROUND is v rounded to an integer

# pi/2 in 33-bit parts (fdlibm's pio2_1, pio2_2, pio2_3 and pio2_3t): q times a part is exact
# for |q| < 2**20, so x - q pi/2 comes out to about 150 bits before the final rounding.
_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32

# sin(r) ~ r + S1 r^3 + ... + S6 r^13 and cos(r) ~ 1 - r^2/2 + C1 r^4 + ... + C6 r^14 on
# [-pi/4, pi/4] (fdlibm's __kernel_sin and __kernel_cos, errors below 2**-58)
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


def sin_cos(x: float) -> tuple[float, float]:
    """(cos x, sin x), one range reduction for both.

    Within 1 ulp for |x| < 2**20 pi/2. Beyond, q pi/2's first part is no longer exact and the
    reduced angle is off by up to about |x| 2**-53 (half an ulp of x, the uncertainty x itself
    carries); for |x| > 2**50 each is one of +-1 and +-0 (finite, meaningless), for inf or NaN NaN.
    """
    q = (x * _TWO_OVER_PI + _ROUND) - _ROUND  # the nearest quadrant, an integer
    # y = x - q pi/2 as y0 + y1: the first subtraction is exact (Sterbenz), the next two are
    # two-sums (their rounding errors kept in the tail)
    r1 = x - q * _PIO2_1
    a = q * _PIO2_2
    r2 = r1 - a
    b2 = r2 - r1
    e2 = (r1 - (r2 - b2)) + (-a - b2)
    a = q * _PIO2_3
    r3 = r2 - a
    b3 = r3 - r2
    e3 = (r2 - (r3 - b3)) + (-a - b3)
    tail = (e2 + e3) - q * _PIO2_3T
    y0 = r3 + tail
    y1 = (r3 - y0) + tail
    tame = abs(x) <= 1125899906842624.0  # 2**50
    y0 = y0 if tame else x - x
    y1 = y1 if tame else 0.0
    z = y0 * y0
    w = z * z
    v = z * y0
    r = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    s = y0 - ((z * (0.5 * y1 - v * r) - y1) - v * _S1)
    s = x if abs(x) < 7.450580596923828e-09 else s  # |x| < 2**-27: sin x rounds to x (and -0)
    r = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * r - y0 * y1))
    # the quadrant q mod 4 as k in -2..2 (+-2 the same): sin and cos swap in odd ones
    k = q - 4.0 * ((q * 0.25 + _ROUND) - _ROUND)
    odd = abs(k) == 1.0
    sin_x = c if odd else s
    cos_x = s if odd else c
    sin_x = -sin_x if (k < 0.0 or k == 2.0) else sin_x
    cos_x = -cos_x if (k > 0.0 or k == -2.0) else cos_x
    return cos_x, sin_x
