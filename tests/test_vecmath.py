"""core.vecmath against glibc's math.*: within 1 ulp everywhere sampled, few results differing
at all, no bias, the special values exact, and the compiled lane loops bit for bit the
functions run as Python; on a smaller sample, against the exact values (decimal, 60 digits):
under 1 ulp off, by how much.

With numba importable the samples run through compiled lane loops (the way the kernels use
them), without it as Python; either way every function sees at least 10**6 inputs.
"""

import math
import platform
import re
from decimal import Decimal, localcontext

import numpy as np
import pytest

from mobility_addon.core import vecmath

try:
    import numba
except ImportError:  # the functions run as Python
    numba = None

N = 1_000_000  # each function's main range
M = 150_000  # its other ranges
# share of results that may differ from glibc's by 1 ulp (measured on the main ranges: cos and
# sin 0.016, atan2 0.0045, asin 0.017, acos 0.0075, exp 0.012, hypot 0.006)
SHARE = {
    "cos": 0.025,
    "sin": 0.025,
    "atan2": 0.008,
    "asin": 0.025,
    "acos": 0.012,
    "exp": 0.02,
    "hypot": 0.01,
}


def signs(rng, n):
    return rng.choice([-1.0, 1.0], n)


def near_quadrants(rng):
    """Doubles nearest k pi/2 and their neighbours up to 4 ulps, k < 2**20: the reduction's
    cancellations."""
    k = rng.integers(1, 2**20, M // 9).astype(float)
    steps = np.arange(-4, 5, dtype=float)
    x = (k * (np.pi / 2))[:, None] + steps * np.spacing(k * (np.pi / 2))[:, None]
    return (x.ravel(),)


CASES = {  # name: (function, inputs from a seeded generator)
    "sin_cos uniform": ("sin_cos", lambda r: (r.uniform(-20.0, 20.0, N),)),
    "sin_cos log-uniform": (
        "sin_cos",
        lambda r: (signs(r, M) * np.exp2(r.uniform(-30.0, 20.0, M)),),
    ),
    "sin_cos near k pi/2": ("sin_cos", near_quadrants),
    "atan2 wide": (  # magnitudes 2**-60..2**60 each: ratios down to 2**-120 and up to 2**120
        "atan2",
        lambda r: tuple(signs(r, N) * np.exp2(r.uniform(-60.0, 60.0, N)) for _ in range(2)),
    ),
    "atan2 unit square": ("atan2", lambda r: (r.uniform(-1.0, 1.0, M), r.uniform(-1.0, 1.0, M))),
    "atan2 subnormal": (
        "atan2",
        lambda r: tuple(signs(r, M) * np.exp2(r.uniform(-1074.0, -1000.0, M)) for _ in range(2)),
    ),
    "atan2 huge": (
        "atan2",
        lambda r: tuple(signs(r, M) * np.exp2(r.uniform(900.0, 1023.9, M)) for _ in range(2)),
    ),
    "asin uniform": ("asin", lambda r: (r.uniform(-1.0, 1.0, N),)),
    "asin near +-1": ("asin", lambda r: (signs(r, M) * (1.0 - np.exp2(r.uniform(-53, -1, M))),)),
    "asin near 0": ("asin", lambda r: (signs(r, M) * np.exp2(r.uniform(-60.0, -1.0, M)),)),
    "acos uniform": ("acos", lambda r: (r.uniform(-1.0, 1.0, N),)),
    "acos near +-1": ("acos", lambda r: (signs(r, M) * (1.0 - np.exp2(r.uniform(-53, -1, M))),)),
    "acos near 0": ("acos", lambda r: (signs(r, M) * np.exp2(r.uniform(-60.0, -1.0, M)),)),
    "exp wide": ("exp", lambda r: (r.uniform(-745.0, 709.0, N),)),
    "exp [-1, 1]": ("exp", lambda r: (r.uniform(-1.0, 1.0, M),)),
    "exp subnormal results": ("exp", lambda r: (r.uniform(-745.1, -708.4, M),)),
    "hypot unit square": ("hypot", lambda r: (r.uniform(-1.0, 1.0, N), r.uniform(-1.0, 1.0, N))),
    "hypot wide": (  # every magnitude: overflow and underflow on the way, subnormal results
        "hypot",
        lambda r: tuple(signs(r, M) * np.exp2(r.uniform(-1074.0, 1023.9, M)) for _ in range(2)),
    ),
    "hypot near the top": (
        "hypot",
        lambda r: tuple(np.exp2(r.uniform(1020.0, 1023.99, M)) for _ in range(2)),
    ),
}


def inputs(name):
    return CASES[name][1](np.random.default_rng(sum(map(ord, name))))


def glibc(function, args):
    """math.*'s results (sin_cos: both); hypot's from numpy, libm's (the numpy route's and numba's
    math.hypot), as CPython's math.hypot is its own (correctly rounded)."""
    if function == "hypot":
        with np.errstate(over="ignore"):
            return (np.hypot(*args),)
    if function == "sin_cos":
        (x,) = args
        return np.array([math.cos(v) for v in x]), np.array([math.sin(v) for v in x])
    reference = getattr(math, function)
    return (np.array([reference(*v) for v in zip(*args)]),)


def in_python(function, args):
    """vecmath's results, run as Python (sin_cos: cos, sin)."""
    f = getattr(vecmath, function)
    values = [f(*v) for v in zip(*(a.tolist() for a in args))]
    return (
        tuple(np.array(v, dtype=float) for v in zip(*values))
        if function == "sin_cos"
        else (np.array(values, dtype=float),)
    )


_loops = {}


def compiled(function, args):
    """vecmath's results from a compiled lane loop (sin_cos: cos, sin), as the kernels take
    them: inlined, numpy's error model."""
    if function not in _loops:
        f = numba.njit(inline="always")(getattr(vecmath, function))
        jit = numba.njit(error_model="numpy")
        if function == "sin_cos":

            def loop(x, c, s):
                for lane in range(x.shape[0]):
                    c[lane], s[lane] = f(x[lane])

        elif function in ("atan2", "hypot"):

            def loop(y, x, out):
                for lane in range(x.shape[0]):
                    out[lane] = f(y[lane], x[lane])

        else:

            def loop(x, out):
                for lane in range(x.shape[0]):
                    out[lane] = f(x[lane])

        _loops[function] = jit(loop)
    outs = tuple(np.empty_like(args[0]) for _ in range(2 if function == "sin_cos" else 1))
    _loops[function](*args, *outs)
    return outs


def ours(function, args):
    return compiled(function, args) if numba is not None else in_python(function, args)


def signed_ulps(a, b):
    """a - b in ulps, counting the doubles between them (across zero too)."""
    ia, ib = a.view(np.int64), b.view(np.int64)
    ia = np.where(ia < 0, np.int64(-(2**63)) - ia, ia)
    ib = np.where(ib < 0, np.int64(-(2**63)) - ib, ib)
    return ia - ib


def ulps(a, b):
    return np.abs(signed_ulps(a, b))


@pytest.mark.parametrize("name", list(CASES))
def test_within_one_ulp_of_glibc(name):
    function = CASES[name][0]
    args = inputs(name)
    names = ("cos", "sin") if function == "sin_cos" else (function,)
    for label, got, want in zip(names, ours(function, args), glibc(function, args)):
        d = ulps(got, want)
        assert d.max() <= 1, "%s: %d ulps at %r" % (label, d.max(), [a[d.argmax()] for a in args])
        share = (d > 0).mean()
        assert share <= SHARE[label], "%s: %.3f differ" % (label, share)
        shift = signed_ulps(got, want).mean()
        print(
            "%s %s: max %d, %.4f differ, mean shift %+.5f ulp"
            % (name, label, d.max(), share, shift)
        )
        assert abs(shift) <= 0.002, "%s: biased by %+.5f ulp" % (label, shift)


@pytest.mark.skipif(numba is None, reason="numba not importable")
@pytest.mark.parametrize("name", list(CASES))
def test_compiled_equals_python(name):
    function = CASES[name][0]
    args = tuple(a[:20_000] for a in inputs(name))
    for got, want in zip(compiled(function, args), in_python(function, args)):
        assert np.array_equal(got.view(np.int64), want.view(np.int64))


@pytest.mark.skipif(
    numba is None or platform.machine() not in ("x86_64", "AMD64"), reason="numba on x86-64"
)
@pytest.mark.parametrize("function", ["sin_cos", "atan2", "asin", "acos", "exp", "hypot"])
def test_lane_loops_vectorise(function):
    """The loop's own function (the assembly's first) calls nothing and multiplies packed
    doubles (SSE2's mulpd at least; AVX-512's on zmm where the processor has it)."""
    name = next(n for n, case in CASES.items() if case[0] == function)
    compiled(function, tuple(a[:64] for a in inputs(name)))
    loop = _loops[function]
    own = loop.inspect_asm(loop.signatures[0]).split("@function")[1]
    assert not re.search(r"^\s*call", own, re.M)
    assert re.search(r"\bv?mulpd\b", own)


def same(a, b):
    """Equal as doubles, zeros by sign, NaN to NaN."""
    return (math.isnan(a) and math.isnan(b)) or (
        a == b and math.copysign(1, a) == math.copysign(1, b)
    )


VARIANTS = {"python": vecmath}
if numba is not None:

    class Compiled:  # each compiled alone, called from Python
        sin_cos = numba.njit(vecmath.sin_cos)
        atan2 = numba.njit(vecmath.atan2)
        asin = numba.njit(vecmath.asin)
        acos = numba.njit(vecmath.acos)
        exp = numba.njit(vecmath.exp)
        hypot = numba.njit(vecmath.hypot)

    VARIANTS["compiled"] = Compiled
SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1.0, -1.0, 1.7e308, -1.7e308, math.inf, -math.inf, math.nan]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_special_values(variant):
    vm = VARIANTS[variant]
    inf, nan, pi = math.inf, math.nan, math.pi
    for x in (0.0, -0.0, 5e-324, -5e-324, 1e-300, pi / 2, pi, -pi, 1e6):
        c, s = vm.sin_cos(x)
        assert same(c, math.cos(x)) and same(s, math.sin(x)), x
    for x in (inf, -inf, nan):
        assert all(math.isnan(v) for v in vm.sin_cos(x))
    assert all(abs(v) <= 1.0 for v in vm.sin_cos(1e300))  # far beyond the range: finite
    # atan2 and hypot as C's on every pair of zeros, subnormals, ones, huge, infinities and NaN
    for y in SPECIAL:
        for x in SPECIAL:
            assert same(vm.atan2(y, x), math.atan2(y, x)), (y, x)
            assert same(vm.hypot(y, x), math.hypot(y, x)), (y, x)
    assert same(vm.atan2(0.0, -1.0), pi) and same(vm.atan2(-0.0, -1.0), -pi)
    assert same(vm.atan2(0.0, 1.0), 0.0) and same(vm.atan2(-0.0, 1.0), -0.0)
    assert same(vm.atan2(0.0, 0.0), 0.0)
    assert same(vm.acos(1.0), 0.0) and vm.acos(-1.0) == pi and vm.acos(0.0) == pi / 2
    assert vm.asin(1.0) == pi / 2 and vm.asin(-1.0) == -pi / 2
    assert same(vm.asin(0.0), 0.0) and same(vm.asin(-0.0), -0.0)
    for x in (1.0 + 2.0**-52, -1.0 - 2.0**-52, 2.0, inf, -inf, nan):
        assert math.isnan(vm.acos(x)) and math.isnan(vm.asin(x)), x
    assert vm.exp(0.0) == 1.0 and vm.exp(-0.0) == 1.0
    assert vm.exp(inf) == inf and same(vm.exp(-inf), 0.0) and math.isnan(vm.exp(nan))
    assert vm.exp(709.79) == inf and vm.exp(1000.0) == inf and vm.exp(1e300) == inf
    assert same(vm.exp(-745.2), 0.0) and same(vm.exp(-1e300), 0.0)
    for x in (-745.13, -745.1, -744.4, -708.4, -708.39, -1e-300, 5e-324, 1.0, 709.78):
        assert abs(vm.exp(x) - math.exp(x)) <= np.spacing(math.exp(x)), x


def test_sin_cos_beyond_its_range():
    """2**20 pi/2 < |x| <= 2**50: off by at most |x| 2**-53 (the uncertainty x carries itself);
    beyond, finite and within [-1, 1]."""
    rng = np.random.default_rng(9)
    x = signs(rng, 5000) * np.exp2(rng.uniform(20.7, 50.0, 5000))
    cos, sin = ours("sin_cos", (x,))
    want_cos, want_sin = glibc("sin_cos", (x,))
    bound = np.abs(x) * 2.0**-53
    assert (np.abs(cos - want_cos) <= bound).all() and (np.abs(sin - want_sin) <= bound).all()
    far = signs(rng, 1000) * np.exp2(rng.uniform(50.0, 1023.9, 1000))
    assert all((np.abs(v) <= 1.0).all() for v in ours("sin_cos", (far,)))


# --- the exact values, in decimal to 60 digits (for a few thousand inputs: pure Python) -------


def _pi():
    def atan_inverse(n):  # atan(1/n) by its series
        x = Decimal(1) / n
        term = total = x
        k = 1
        while abs(term) > Decimal(10) ** -70:
            term *= -x * x
            k += 2
            total += term / k
        return total

    with localcontext() as ctx:
        ctx.prec = 70
        return 4 * (4 * atan_inverse(5) - atan_inverse(239))  # Machin


PI = _pi()


def exact_sin_cos(x):
    q = (Decimal(x) / (PI / 2)).to_integral_value()
    r = Decimal(x) - q * PI / 2
    s = term = r
    k = 1
    while abs(term) > Decimal(10) ** -70:
        term = -term * r * r / ((k + 1) * (k + 2))
        k += 2
        s += term
    c = term = Decimal(1)
    k = 0
    while abs(term) > Decimal(10) ** -70:
        term = -term * r * r / ((k + 1) * (k + 2))
        k += 2
        c += term
    return [(c, s), (-s, c), (-c, -s), (s, -c)][int(q) % 4]


def exact_atan(t):
    t = Decimal(t)
    sign, t = (-1 if t < 0 else 1), abs(t)
    inverse = t > 1
    t = 1 / t if inverse else t
    halvings = 0
    while t > Decimal("0.1"):  # atan t = 2 atan(t / (1 + sqrt(1 + t^2)))
        t /= 1 + (1 + t * t).sqrt()
        halvings += 1
    total = term = t
    k = 1
    while abs(term) > Decimal(10) ** -70:
        term *= -t * t
        k += 2
        total += term / k
    total *= 2**halvings
    return sign * (PI / 2 - total if inverse else total)


def exact_atan2(y, x):
    if x == 0:
        return PI / 2 if y > 0 else -PI / 2
    a = exact_atan(Decimal(y) / Decimal(x))
    return a if x > 0 else (a + PI if y >= 0 else a - PI)


def exact_asin(x):
    x = Decimal(x)
    return PI / 2 * x if abs(x) == 1 else exact_atan(x / (1 - x * x).sqrt())


EXACT = {
    "cos": lambda x: exact_sin_cos(x)[0],
    "sin": lambda x: exact_sin_cos(x)[1],
    "atan2": exact_atan2,
    "asin": exact_asin,
    "acos": lambda x: PI / 2 - exact_asin(x),
    "exp": lambda x: Decimal(x).exp(),
    "hypot": lambda y, x: (Decimal(y) * Decimal(y) + Decimal(x) * Decimal(x)).sqrt(),
}


OURS = {
    "cos": lambda x: vecmath.sin_cos(x)[0],
    "sin": lambda x: vecmath.sin_cos(x)[1],
    "atan2": vecmath.atan2,
    "asin": vecmath.asin,
    "acos": vecmath.acos,
    "exp": vecmath.exp,
    "hypot": vecmath.hypot,
}


GLIBC = {
    "cos": math.cos,
    "sin": math.sin,
    "atan2": math.atan2,
    "asin": math.asin,
    "acos": math.acos,
    "exp": math.exp,
    "hypot": lambda y, x: float(np.hypot(y, x)),  # libm's, as in glibc() above
}


def ulps_off(value, exact):
    """(value - exact) in ulps of the exact value's binade."""
    m, e = math.frexp(float(exact))
    if abs(m) == 0.5 and abs(Decimal(float(exact))) > abs(exact):  # just below a power of 2
        e -= 1
    return float((Decimal(value) - exact) / Decimal(2.0 ** max(e - 53, -1074)))


def hard_inputs(rng, n):
    """name: inputs, each function's main range and its hardest part."""
    unit = rng.uniform(-1.0, 1.0, (3, n))
    return {
        "cos": (np.concatenate([rng.uniform(-20, 20, n), near_quadrants(rng)[0][:n]]),),
        "sin": (np.concatenate([rng.uniform(-20, 20, n), near_quadrants(rng)[0][:n]]),),
        "atan2": (unit[0], unit[1]),
        "asin": (np.concatenate([unit[2], 1.0 - np.exp2(rng.uniform(-53, -1, n))]),),
        "acos": (np.concatenate([unit[2], -1.0 + np.exp2(rng.uniform(-53, -1, n))]),),
        "exp": (np.concatenate([rng.uniform(-745.0, 709.0, n), rng.uniform(-1.0, 1.0, n)]),),
        "hypot": (unit[1], unit[2]),
    }


def test_under_one_ulp_of_the_exact():
    """Ours at most 0.75 ulp off (measured up to 0.64: within 1 ulp of the correctly rounded),
    glibc's at most 0.55 (the reference checked by glibc's nearly correct rounding)."""
    with localcontext() as ctx:
        ctx.prec = 60
        for label, args in hard_inputs(np.random.default_rng(8), 1000).items():
            exact, ours_f, glibc_f = EXACT[label], OURS[label], GLIBC[label]
            worst_ours = worst_glibc = 0.0
            for v in zip(*(a.tolist() for a in args)):
                e = exact(*v)
                worst_ours = max(worst_ours, abs(ulps_off(ours_f(*v), e)))
                worst_glibc = max(worst_glibc, abs(ulps_off(glibc_f(*v), e)))
            print("%s: ours %.3f, glibc %.3f ulp off at most" % (label, worst_ours, worst_glibc))
            assert worst_glibc <= 0.55, (label, worst_glibc)
            assert worst_ours <= 0.75, (label, worst_ours)
