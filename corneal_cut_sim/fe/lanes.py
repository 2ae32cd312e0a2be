"""Branch-free scalar building blocks for kernels that LLVM vectorises across a block of lanes.

A vectorised kernel runs its work in short loops over ``LANES`` elements (the lane loop
innermost). LLVM widens such a loop into SIMD code only if its body has no calls it cannot
widen and no stores that may alias its loads: so exp and log are written here as polynomials
on the float's bits (no libm call; within 2 ulp; :func:`log3` three logs with one division),
and a kernel keeps its intermediate lane arrays on the stack (:func:`stack_f64`, wrapped by
``numba.carray``), which LLVM knows does not alias the kernel's arguments. :func:`row_f64`
views a row of an array without numba's reference counting; :func:`scalar_index` keeps a loop
of node gathers scalar.

No fast-math flags: the kernels are IEEE arithmetic as written, which LLVM may only transform
into code of the same results, so that every compiled copy of a kernel gives the same bits
(numba compiles a callee once on its own and again inside each caller's module, and a process
runs one or the other depending on what it compiled and what it loaded from the cache). The
multiply-adds are written as fused ones where a kernel wants them (:func:`fma`, :func:`dot3`,
the polynomials' Horner steps): an explicit FMA rounds once in every copy, where the
'contract' flag would let each copy fuse its own choice of them.
"""
import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

#: lanes of a block: 16 doubles, two AVX-512 (four AVX2) registers per operation; the more
#: independent chains hide the latency of the Jacobi sweeps' square roots and divisions
LANES = 16

_LN2_HI = 6.93147180369123816490e-01  # ln 2 with its low 32 bits zero: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10  # ln 2 - _LN2_HI
_INV_LN2 = 1.4426950408889634
_SQRT2 = 1.4142135623730951
_MANT = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000


@intrinsic
def _bits(typingctx, x):
    """The int64 bit pattern of a float64."""
    sig = types.int64(types.float64)

    def impl(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return sig, impl


@intrinsic
def _from_bits(typingctx, i):
    """The float64 of an int64 bit pattern."""
    sig = types.float64(types.int64)

    def impl(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return sig, impl


@intrinsic
def fma(typingctx, a, b, c):
    """a b + c rounded once (LLVM's fma, which the loop vectoriser widens): an explicit fused
    multiply-add, the same in every compiled copy (a fast-math 'contract' flag would leave
    the fusing to the optimiser, copy by copy). On a CPU without FMA instructions LLVM calls
    the C library's fma instead: the same results, slower."""
    if not all(isinstance(t, types.Float) for t in (a, b, c)):
        return None
    sig = types.float64(types.float64, types.float64, types.float64)

    def impl(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()] * 3)
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.fma.f64")
        return builder.call(fn, args)
    return sig, impl


@njit(inline="always")
def dot3(a0, a1, a2, b0, b1, b2):
    """a0 b0 + a1 b1 + a2 b2 in two fused multiply-adds."""
    return fma(a0, b0, fma(a1, b1, a2 * b2))


@intrinsic
def stack_f64(typingctx, n):
    """Pointer to n (a literal int) float64 on the calling function's stack."""
    if not isinstance(n, types.IntegerLiteral):
        return None
    sig = types.CPointer(types.float64)(n)

    def impl(context, builder, signature, args):
        size = context.get_constant(types.intp, signature.args[0].literal_value)
        return cgutils.alloca_once(builder, ir.DoubleType(), size=size)
    return sig, impl


@intrinsic
def row_f64(typingctx, arr, i):
    """Pointer to the first float64 of arr[i], arr a C-contiguous float64 array of 2 or more
    dimensions (wrapped by ``numba.carray`` it is a view without numba's reference counting,
    whose atomics every array view costs)."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.float64 and arr.layout == "C"
            and arr.ndim >= 2 and isinstance(i, types.Integer)):
        return None
    sig = types.CPointer(types.float64)(arr, i)

    def impl(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        row = context.get_constant(types.intp, 1)
        for extent in cgutils.unpack_tuple(builder, ary.shape)[1:]:
            row = builder.mul(row, extent)
        idx = context.cast(builder, args[1], signature.args[1], types.intp)
        return builder.gep(ary.data, [builder.mul(idx, row)])
    return sig, impl


# coefficients 2 / (2k + 1), k = 1..10, of log(1 + f) = 2 s + s R(s^2), s = f / (2 + f):
# the truncation error is below 1e-17 relative for |s| <= 3 - 2 sqrt(2)
_LG = tuple(2.0 / (2 * k + 1) for k in range(1, 11))
# 1 / k!, k = 2..13, for expm1(r) on |r| <= ln(2) / 2 (truncation below 1e-17 relative)
_EX = tuple(1.0 / math.factorial(k) for k in range(2, 14))


@njit(inline="always", error_model="numpy")
def _log_reduce(x):
    """fdlibm's reduction of a positive normal x = 2^k (1 + f), 1 + f in [sqrt(2)/2, sqrt(2)):
    (k as a float, f)."""
    b = _bits(x)
    k = (b >> 52) - 1023
    m = _from_bits((b & _MANT) | _ONE_BITS)  # x = 2^k m, m in [1, 2)
    big = m > _SQRT2
    m = 0.5 * m if big else m
    return float(k) + (1.0 if big else 0.0), m - 1.0


@njit(inline="always", error_model="numpy")
def _log_finish(kf, f, s):
    """log(2^kf (1 + f)) from s = f / (2 + f) (fdlibm: log(1 + f) = 2 s + s R(s^2))."""
    z = s * s
    r = z * fma(z, fma(z, fma(z, fma(z, fma(z, fma(z, fma(z, fma(z, fma(
        z, _LG[9], _LG[8]), _LG[7]), _LG[6]), _LG[5]), _LG[4]), _LG[3]), _LG[2]), _LG[1]),
        _LG[0])
    hfsq = 0.5 * f * f
    return kf * _LN2_HI - ((hfsq - (s * (hfsq + r) + kf * _LN2_LO)) - f)


@njit(inline="always", error_model="numpy")
def log(x):
    """Natural log of a positive normal float64 (fdlibm's reduction; about 1 ulp)."""
    kf, f = _log_reduce(x)
    return _log_finish(kf, f, f / (2.0 + f))


@njit(inline="always", error_model="numpy")
def log3(x0, x1, x2):
    """(log x0, log x1, log x2) of positive normal float64 with one division for the three
    (the three quotients f / (2 + f) from one reciprocal of the product of the 2 + f, each
    in [2 - 0.3, 2 + 0.42]; about 2 ulp)."""
    k0, f0 = _log_reduce(x0)
    k1, f1 = _log_reduce(x1)
    k2, f2 = _log_reduce(x2)
    d0, d1, d2 = 2.0 + f0, 2.0 + f1, 2.0 + f2
    inv = 1.0 / (d0 * d1 * d2)
    return (_log_finish(k0, f0, f0 * (d1 * d2 * inv)), _log_finish(k1, f1, f1 * (d0 * d2 * inv)),
            _log_finish(k2, f2, f2 * (d0 * d1 * inv)))


@njit(inline="always", error_model="numpy")
def exp_expm1(x):
    """(exp(x), exp(x) - 1) of a float64, x clamped to [-700, 700]; expm1 keeps its relative
    accuracy as x -> 0 (about 1 ulp both)."""
    x = min(max(x, -700.0), 700.0)
    kf = np.floor(x * _INV_LN2 + 0.5)
    r = (x - kf * _LN2_HI) - kf * _LN2_LO  # |r| <= ln(2) / 2
    p = fma(r * r, fma(r, fma(r, fma(r, fma(r, fma(r, fma(r, fma(r, fma(r, fma(r, fma(r, fma(
        r, _EX[11], _EX[10]), _EX[9]), _EX[8]), _EX[7]), _EX[6]), _EX[5]), _EX[4]), _EX[3]),
        _EX[2]), _EX[1]), _EX[0]), r)  # expm1(r)
    two_k = _from_bits((np.int64(kf) + 1023) << 52)
    return fma(two_k, p, two_k), fma(two_k, p, two_k - 1.0)


@intrinsic
def scalar_index(typingctx, i):
    """i unchanged, through an empty inline asm: LLVM keeps the loop that uses it scalar (for
    the node gathers, where scalar loads beat SIMD gathers)."""
    sig = types.int64(types.int64)

    def impl(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [ir.IntType(64)])
        return builder.asm(fnty, "", "=r,0", [args[0]], side_effect=False)
    return sig, impl
