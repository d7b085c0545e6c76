"""Double-precision sine and cosine, arc tangent, arc sine and cosine, the exponential and hypot
that a compiled loop over lanes can vectorise: libm's are scalar calls, which stop LLVM's
vectoriser (numba here has no SVML, and SVML cannot ship in a GPL add-on).

Plain Python written for numba's compiler (the kernels compile these with ``inline="always"``);
without numba they run as Python, bit for bit the same (no fast-math, so no contraction to FMA).
Each is self-contained (none calls another). Branch-free: every path is computed and the answer
chosen with conditional expressions on values, which LLVM turns into blends; the only calls are
``abs``, ``math.sqrt`` and ``math.copysign``, intrinsics that vectorise, and ``exp`` makes 2**k
from its bit pattern (an integer shift and a view, which vectorise too). No division has a zero
divisor, so Python raises nothing; numba's default error model still checks each division for
one, a branch LLVM does not vectorise, so a loop calling ``atan2``, ``asin``, ``acos`` or
``hypot`` must be compiled with ``error_model="numpy"`` (as the kernels are).

Each function is within 1 ulp of the correctly rounded result (at most about 0.5 to 0.65 ulp
off it); glibc's ``math.*`` agree with ours on all but 0.5 to 2 % of inputs, by 1 ulp, with no
bias either way (tests/test_vecmath.py).

The algorithms are fdlibm's (Sun Microsystems, via FreeBSD msun: ``e_rem_pio2``,
``k_sin``/``k_cos``, ``s_atan``, ``e_asin``, ``e_acos``, ``e_exp``'s reduction), written again
without their branches, with the large parts of each sum added exactly (two-sums) where fdlibm
rounds them; ``atan2`` also adds back its quotient's rounding error (Dekker's exact product),
``exp`` takes the Taylor series in place of fdlibm's rational form. ``hypot`` is ours.
"""

from __future__ import annotations

import math

import numpy as np

_ROUND = 6755399441055744.0  # 1.5 * 2**52: (v + _ROUND) - _ROUND is v rounded to an integer
_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's split of a double into two 26-bit halves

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
    h = _SPLIT * y0
    yh = h - (h - y0)
    yl = y0 - yh
    zl = ((yh * yh - z) + 2.0 * yh * yl) + yl * yl  # y0^2 = z + zl exactly (Dekker): z's
    # rounding, 1/4 ulp of cos in 1 - z/2, would double the results differing from glibc
    w = z * z
    v = z * y0
    r = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    s = y0 - ((z * (0.5 * y1 - v * r) - y1) - (v * _S1 + (y0 * zl) * _S1))
    s = x if abs(x) < 7.450580596923828e-09 else s  # |x| < 2**-27: sin x rounds to x (and -0)
    r = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + (z * r - (y0 * y1 + 0.5 * zl)))
    # the quadrant q mod 4 as k in -2..2 (+-2 the same): sin and cos swap in odd ones
    k = q - 4.0 * ((q * 0.25 + _ROUND) - _ROUND)
    odd = abs(k) == 1.0
    sin_x = c if odd else s
    cos_x = s if odd else c
    sin_x = -sin_x if (k < 0.0 or k == 2.0) else sin_x
    cos_x = -cos_x if (k > 0.0 or k == -2.0) else cos_x
    return cos_x, sin_x


_PIO2_HI = 1.57079632679489655800e00  # math.pi / 2
_PIO2_LO = 6.12323399573676603587e-17  # pi/2 - _PIO2_HI
_PI_HI = 3.14159265358979311600e00  # math.pi
_PI_LO = 1.22464679914735317720e-16
_PIO4_HI = 7.85398163397448278999e-01  # atan(1)

# atan(t) ~ t - t^3 (A0 + A1 t^2 + ... + A10 t^20) for |t| <= 7/16 (fdlibm's aT)
_A0 = 3.33333333333329318027e-01
_A1 = -1.99999999998764832476e-01
_A2 = 1.42857142725034663711e-01
_A3 = -1.11111104054623557880e-01
_A4 = 9.09088713343650656196e-02
_A5 = -7.69187620504482999495e-02
_A6 = 6.66107313738753120669e-02
_A7 = -5.83357013379057348645e-02
_A8 = 4.97687799461593236017e-02
_A9 = -3.65315727442169155270e-02
_A10 = 1.62858201153657823623e-02
_ATAN_HALF_HI = 4.63647609000806093515e-01  # atan(1/2)
_ATAN_HALF_LO = 2.26987774529616870924e-17
_ATAN_ONE_LO = 3.06161699786838301793e-17  # atan(1) - _PIO4_HI


def atan2(y: float, x: float) -> float:
    """The angle of (x, y) in [-pi, pi], C's atan2 at zeros (by their signs) and infinities.

    With num = min(|x|, |y|), den = max(|x|, |y|): atan(num / den) as fdlibm's atan, atan(c)
    plus the series of u = (num - c den) / (den + c num) for c = 0, 1/2 or 1, the quotient's
    rounding error added back (Dekker's exact product), then placed in its octant with pi/2 and
    pi in two parts; the large parts summed exactly (two-sums), so only the last addition
    rounds much.
    """
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    den = den if den > 0.0 else 1.0  # both zero: u = 0
    # both scaled near 1 (exactly, by a power of two) so Dekker's split neither overflows nor
    # loses its low part below the normal range
    f = 2.0**-600 if den > 2.0**600 else (2.0**600 if den < 2.0**-400 else 1.0)
    num = num * f
    den = den * f
    low = num < 0.4375 * den
    c = 0.0 if low else (0.5 if num < 0.6875 * den else 1.0)
    hi = 0.0 if low else (_ATAN_HALF_HI if c == 0.5 else _PIO4_HI)
    lo = 0.0 if low else (_ATAN_HALF_LO if c == 0.5 else _ATAN_ONE_LO)
    n = num - c * den  # exact (Sterbenz)
    d = den + c * num
    d_error = (den - d) + c * num  # den + c num = d + d_error exactly
    u = n / d
    u = u if u == u else 0.0  # both infinite: the diagonal
    # u's error, (n - u (d + d_error)) / d, over 1 + u^2 (atan's slope); u d exact in two parts
    p = u * d
    h = _SPLIT * u
    uh = h - (h - u)
    ul = u - uh
    h = _SPLIT * d
    dh = h - (h - d)
    dl = d - dh
    pe = ((uh * dh - p) + uh * dl + ul * dh) + ul * dl
    du = (((n - p) - pe) - u * d_error) / (d * (1.0 + u * u))
    du = du if abs(du) <= abs(u) * 2.0**-51 else 0.0  # NaN from inf, noise from underflow
    z = u * u
    w = z * z
    s1 = z * (_A0 + w * (_A2 + w * (_A4 + w * (_A6 + w * (_A8 + w * _A10)))))
    s2 = w * (_A1 + w * (_A3 + w * (_A5 + w * (_A7 + w * _A9))))
    # the octant: a, pi/2 - a, pi - a or pi/2 + a for a = hi + u + (lo + du - u (s1 + s2))
    negative_x = math.copysign(1.0, x) < 0.0
    big = _PIO2_HI if swap else (_PI_HI if negative_x else 0.0)
    small = _PIO2_LO if swap else (_PI_LO if negative_x else 0.0)
    sign = -1.0 if swap != negative_x else 1.0
    h1 = big + sign * hi  # |big| >= |hi| and |h1| >= |u| (or hi = big = 0): fast two-sums
    h2 = h1 + sign * u
    errors = ((big - h1) + sign * hi) + ((h1 - h2) + sign * u)
    angle = h2 + (errors + (small + sign * ((lo + du) - u * (s1 + s2))))
    angle = math.copysign(angle, y)
    return angle if (x == x) & (y == y) else x + y


# asin(v) ~ v + v^3 R(v^2), R = P / Q rational, for |v| <= 1/2 (fdlibm's pS and qS)
_P0 = 1.66666666666666657415e-01
_P1 = -3.25565818622400915405e-01
_P2 = 2.01212532134862925881e-01
_P3 = -4.00555345006794114027e-02
_P4 = 7.91534994289814532176e-04
_P5 = 3.47933107596021167570e-05
_Q1 = -2.40339491173441421878e00
_Q2 = 2.02094576023350569471e00
_Q3 = -6.88283971605453293030e-01
_Q4 = 7.70381505559019352791e-02


def asin(x: float) -> float:
    """Arc sine in [-pi/2, pi/2]; NaN outside [-1, 1].

    |x| < 1/2: the series; beyond, pi/2 - 2 asin(s), s = sqrt((1 - |x|) / 2) = f + c with f
    its high half (Veltkamp) and c the rest, pi/2 - 2 f summed exactly (two-sum).
    """
    ax = abs(x)
    t = x * x if ax < 0.5 else (1.0 - ax) * 0.5  # 1 - |x| exact (Sterbenz)
    t = t if t > 0.0 else 0.0  # |x| > 1 (NaN below): no sqrt of a negative
    p = t * (_P0 + t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5)))))
    q = 1.0 + t * (_Q1 + t * (_Q2 + t * (_Q3 + t * _Q4)))
    r = p / q
    s = math.sqrt(t)
    h = _SPLIT * s
    f = h - (h - s)  # 26 bits: f f exact, t - f f exact
    c = (t - f * f) / (s + f if s > 0.0 else 1.0)  # sqrt(t) = f + c
    h = _PIO2_HI - 2.0 * f
    outer = h + (((_PIO2_HI - h) - 2.0 * f) + (_PIO2_LO - 2.0 * (c + s * r)))
    angle = x + x * r if ax < 0.5 else math.copysign(outer, x)
    return angle if ax <= 1.0 else math.nan


def acos(x: float) -> float:
    """Arc cosine in [0, pi]; acos(1) = 0, acos(-1) = math.pi, NaN outside [-1, 1].

    |x| < 1/2: pi/2 - asin(x) by the series; beyond, 2 asin(s) from 0 or pi, s = sqrt((1 -
    |x|) / 2) = f + c as in ``asin``; pi/2 - x and pi - 2 f summed exactly (two-sums).
    """
    ax = abs(x)
    t = x * x if ax < 0.5 else (1.0 - ax) * 0.5
    t = t if t > 0.0 else 0.0
    p = t * (_P0 + t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5)))))
    q = 1.0 + t * (_Q1 + t * (_Q2 + t * (_Q3 + t * _Q4)))
    r = p / q
    s = math.sqrt(t)
    h = _SPLIT * s
    f = h - (h - s)
    c = (t - f * f) / (s + f if s > 0.0 else 1.0)
    above = 2.0 * (f + (c + s * r))
    h = _PI_HI - 2.0 * f
    below = h + (((_PI_HI - h) - 2.0 * f) + (_PI_LO - 2.0 * (c + s * r)))
    h = _PIO2_HI - x
    middle = h + (((_PIO2_HI - h) - x) + (_PIO2_LO - x * r))
    angle = middle if ax < 0.5 else (below if x < 0.0 else above)
    return angle if ax <= 1.0 else math.nan


# ln 2 in two parts (fdlibm's e_exp), k ln2_hi exact for |k| < 2**11; e**r - 1 - r by its
# Taylor series to r^14 (the next term below 2**-62 for |r| <= ln2/2; stopping at r^13 would
# leave out r^14/14! > 0, about 0.02 ulp, and round down more often than up)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_X2 = 0.5  # 1/2!
_X3 = 0.16666666666666666  # 1/3!
_X4 = 0.041666666666666664  # 1/4!
_X5 = 0.008333333333333333  # 1/5!
_X6 = 0.001388888888888889  # 1/6!
_X7 = 0.0001984126984126984  # 1/7!
_X8 = 2.48015873015873e-05  # 1/8!
_X9 = 2.7557319223985893e-06  # 1/9!
_X10 = 2.755731922398589e-07  # 1/10!
_X11 = 2.505210838544172e-08  # 1/11!
_X12 = 2.08767569878681e-09  # 1/12!
_X13 = 1.6059043836821613e-10  # 1/13!
_X14 = 1.1470745597729725e-11  # 1/14!


def exp(x: float) -> float:
    """e**x: 0 below about -745.13, inf above about 709.78, exp(0) = 1, NaN for NaN.

    x = k ln2 + hi - lo (fdlibm's reduction, |hi - lo| <= ln2/2); e**(hi - lo) = (1 + hi) +
    (-lo + the series' rest), 1 + hi summed exactly (two-sum) so only the last addition rounds
    much; times 2**k built in two halves (2**1024 and the subnormal range need no special case).
    """
    v = x if x == x else 0.0
    v = -800.0 if v < -800.0 else (800.0 if v > 800.0 else v)  # beyond: 0 or inf anyway
    k = (v * _INV_LN2 + _ROUND) - _ROUND
    hi = v - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    p = r * (_X8 + r * (_X9 + r * (_X10 + r * (_X11 + r * (_X12 + r * (_X13 + r * _X14))))))
    p = r * r * (_X2 + r * (_X3 + r * (_X4 + r * (_X5 + r * (_X6 + r * (_X7 + p))))))
    # (1 - s) + hi: the rounding error of 1 + hi; r ((hi - r) - lo): the series' slope times
    # r's rounding error (hi - lo rounds off lo's bits the same way for every hi of a binade,
    # so leaving it out biases the result)
    s = 1.0 + hi
    y = s + (((1.0 - s) + hi) + ((p - lo) + (r + 0.5 * r * r) * ((hi - r) - lo)))
    half = (k * 0.5 + _ROUND) - _ROUND  # 2**k = 2**half 2**(k - half), |half| <= 577
    scale = float(np.int64(int(half + 1023.0) << 52).view(np.float64))
    odd = k - 2.0 * half  # -1, 0 or 1
    e = y * scale * (scale * (2.0 if odd > 0.0 else (0.5 if odd < 0.0 else 1.0)))
    return e if x == x else x


def hypot(x: float, y: float) -> float:
    """sqrt(x^2 + y^2) without overflow or underflow on the way; C's hypot at infinities (inf,
    even with a NaN) and NaN.

    Both scaled near 1 by a power of two, their squares and sum exact in two parts (Dekker,
    two-sum), the square root corrected by the rest: (sum - r^2) / 2r.
    """
    ax = abs(x)
    ay = abs(y)
    big = ax if ax > ay else ay
    small = ay if ax > ay else ax
    huge = big > 2.0**500
    f = 2.0**-600 if huge else (2.0**600 if big < 2.0**-500 else 1.0)
    big = big * f
    small = small * f  # may underflow: then below big's last bit anyway
    h = _SPLIT * big
    bh = h - (h - big)
    bl = big - bh
    b2 = big * big
    b2_error = ((bh * bh - b2) + 2.0 * bh * bl) + bl * bl
    h = _SPLIT * small
    sh = h - (h - small)
    sl = small - sh
    s2 = small * small
    s2_error = ((sh * sh - s2) + 2.0 * sh * sl) + sl * sl
    total = b2 + s2  # b2 >= s2: a fast two-sum
    rest = ((b2 - total) + s2) + (b2_error + s2_error)
    r = math.sqrt(total)
    h = _SPLIT * r
    rh = h - (h - r)
    rl = r - rh
    r2 = r * r
    r2_error = ((rh * rh - r2) + 2.0 * rh * rl) + rl * rl
    r = r + (((total - r2) - r2_error) + rest) / (r + r if r > 0.0 else 1.0)
    r = r * (2.0**600 if huge else (2.0**-600 if f > 1.0 else 1.0))
    return math.inf if (ax == math.inf) | (ay == math.inf) else r
