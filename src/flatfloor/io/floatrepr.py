"""Python's ``repr`` of many floats at once, compiled: the CSV rows of ``timeseries.csv``.

``repr(x)`` of a float is the shortest decimal string that reads back as ``x`` (of those,
the closest to ``x``), written as Python writes it: fixed notation with at least one digit
after the point when the decimal exponent is in [−4, 16), ``d.ddde±XX`` otherwise, and
``inf``, ``-inf``, ``nan``. CPython finds the digits with David Gay's arbitrary-precision
algorithm, about a microsecond per 17-digit value; a run of hours writes millions of them.

:func:`csv_text` formats a whole table in one compiled call (which does not hold the GIL),
the digits found by Ulf Adams' Ryū algorithm (PLDI 2018: the shortest, correctly rounded
digits from a 128-bit product with a table of powers of five, here written for numba), then
laid out as ``repr`` does. The text is byte for byte what ``",".join(map(repr, row))`` gives
for each row (the tests compare the two on hundreds of thousands of values, including
subnormals, powers of two and ten and their neighbours).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from llvmlite import ir as llvm_ir
from numba.core import types
from numba.extending import intrinsic
from numpy.typing import NDArray

_POW5_BITS = 125
"""Bits kept of each power of five (and of each inverse) in the tables."""


def _pow5_tables() -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``(inverse, power)``: for i < 342, ⌊2^(bits(5^i) − 1 + 125) / 5^i⌋ + 1, and for
    i < 326, 5^i scaled to 125 bits (truncated); each as (low, high) 64-bit halves (the bit
    patterns, in int64)."""
    inv = np.zeros((342, 2), dtype=np.uint64)
    pw = np.zeros((326, 2), dtype=np.uint64)
    mask = (1 << 64) - 1
    for i in range(342):
        p = 5**i
        v = (1 << (p.bit_length() - 1 + _POW5_BITS)) // p + 1
        inv[i] = (v & mask, v >> 64)
    for i in range(326):
        p = 5**i
        shift = p.bit_length() - _POW5_BITS
        v = p >> shift if shift >= 0 else p << -shift
        pw[i] = (v & mask, v >> 64)
    return inv.view(np.int64), pw.view(np.int64)


_INV_TABLE, _POW_TABLE = _pow5_tables()

_I64 = llvm_ir.IntType(64)
_I128 = llvm_ir.IntType(128)


@intrinsic
def _mul_shift(typingctx: Any, m: Any, lo: Any, hi: Any, j: Any) -> Any:  # pragma: no cover
    """``(m · (hi·2^64 + lo)) >> j`` of unsigned 64-bit ``m``, ``lo``, ``hi`` (given as int64
    bit patterns), 64 ≤ j < 192, truncated to 64 bits: the 128-bit step of Ryū."""
    if not all(isinstance(v, types.Integer) for v in (m, lo, hi, j)):
        return None
    sig = types.int64(types.int64, types.int64, types.int64, types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        vm, vlo, vhi, vj = args
        wide = builder.zext(vm, _I128)
        b0 = builder.mul(wide, builder.zext(vlo, _I128))
        b2 = builder.mul(wide, builder.zext(vhi, _I128))
        total = builder.add(builder.lshr(b0, llvm_ir.Constant(_I128, 64)), b2)
        shift = builder.zext(builder.sub(vj, llvm_ir.Constant(_I64, 64)), _I128)
        return builder.trunc(builder.lshr(total, shift), _I64)

    return sig, codegen


_jit = numba.njit(cache=True, inline="always")


@_jit
def _pow5_factor(v: int) -> int:
    count = 0
    while v % 5 == 0:
        v //= 5
        count += 1
    return count


@_jit
def _shortest(mantissa: int, exponent: int, inv: NDArray[np.int64], pw: NDArray[np.int64]
              ) -> tuple[int, int]:  # pragma: no cover - compiled
    """The shortest decimal ``digits · 10^e`` that reads back as the finite, nonzero double
    of IEEE fields ``mantissa`` (52 bits) and ``exponent`` (11 bits); of those, the closest
    (ties to an even last digit). Returns ``(digits, e)``."""
    if exponent == 0:
        e2 = 1 - 1023 - 52 - 2
        m2 = mantissa
    else:
        e2 = exponent - 1023 - 52 - 2
        m2 = (1 << 52) | mantissa
    accept_bounds = (m2 & 1) == 0
    mv = 4 * m2
    mm_shift = 1 if (mantissa != 0 or exponent <= 1) else 0
    vm_zeros = False
    vr_zeros = False
    if e2 >= 0:
        q = ((e2 * 78913) >> 18) - (1 if e2 > 3 else 0)  # ⌊log10 2^e2⌋ (− 1)
        e10 = q
        k = _POW5_BITS + (((q * 1217359) >> 19) + 1) - 1
        i = -e2 + q + k
        lo, hi = inv[q, 0], inv[q, 1]
        vr = _mul_shift(mv, lo, hi, i)
        vp = _mul_shift(mv + 2, lo, hi, i)
        vm = _mul_shift(mv - 1 - mm_shift, lo, hi, i)
        if q <= 21:
            if mv % 5 == 0:
                vr_zeros = _pow5_factor(mv) >= q
            elif accept_bounds:
                vm_zeros = _pow5_factor(mv - 1 - mm_shift) >= q
            elif _pow5_factor(mv + 2) >= q:
                vp -= 1
    else:
        q = ((-e2 * 732923) >> 20) - (1 if -e2 > 1 else 0)  # ⌊log10 5^−e2⌋ (− 1)
        e10 = q + e2
        i = -e2 - q
        k = (((i * 1217359) >> 19) + 1) - _POW5_BITS
        j = q - k
        lo, hi = pw[i, 0], pw[i, 1]
        vr = _mul_shift(mv, lo, hi, j)
        vp = _mul_shift(mv + 2, lo, hi, j)
        vm = _mul_shift(mv - 1 - mm_shift, lo, hi, j)
        if q <= 1:
            vr_zeros = True
            if accept_bounds:
                vm_zeros = mm_shift == 1
            else:
                vp -= 1
        elif q < 63:
            vr_zeros = (mv & ((1 << q) - 1)) == 0
    removed = 0
    last = 0
    if vm_zeros or vr_zeros:  # the rare, general case
        while vp // 10 > vm // 10:
            vm_zeros = vm_zeros and vm % 10 == 0
            vr_zeros = vr_zeros and last == 0
            last = vr % 10
            vr //= 10
            vp //= 10
            vm //= 10
            removed += 1
        if vm_zeros:
            while vm % 10 == 0:
                vr_zeros = vr_zeros and last == 0
                last = vr % 10
                vr //= 10
                vp //= 10
                vm //= 10
                removed += 1
        if vr_zeros and last == 5 and vr % 2 == 0:
            last = 4  # an exact tie: to the even digit
        up = (vr == vm and (not accept_bounds or not vm_zeros)) or last >= 5
        output = vr + (1 if up else 0)
    else:
        round_up = False
        if vp // 100 > vm // 100:
            round_up = vr % 100 >= 50
            vr //= 100
            vp //= 100
            vm //= 100
            removed += 2
        while vp // 10 > vm // 10:
            round_up = vr % 10 >= 5
            vr //= 10
            vp //= 10
            vm //= 10
            removed += 1
        output = vr + (1 if (vr == vm or round_up) else 0)
    return output, e10 + removed


_POW10 = np.array([10**k for k in range(19)], dtype=np.int64)
_PAIRS = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode(), dtype=np.uint8).copy()
"""The digits of 00, 01, …, 99."""


@_jit
def _put3(out: NDArray[np.uint8], pos: int, a: int, b: int, c: int) -> int:  # pragma: no cover
    out[pos] = a
    out[pos + 1] = b
    out[pos + 2] = c
    return pos + 3


_U1, _U10, _U48, _U100 = np.uint64(1), np.uint64(10), np.uint64(48), np.uint64(100)


@_jit
def _digits(out: NDArray[np.uint8], end: int, value: int, n: int,
            pairs: NDArray[np.uint8]) -> None:  # pragma: no cover - compiled
    """Write the ``n`` last decimal digits of ``value`` ≥ 0 (with leading zeros) before
    ``out[end]``, two at a time (unsigned arithmetic: no floor-division fix-ups)."""
    v = np.uint64(value)
    while n >= 2:
        r = v % _U100
        v //= _U100
        out[end - 1] = pairs[r + r + _U1]
        out[end - 2] = pairs[r + r]
        end -= 2
        n -= 2
    if n:
        out[end - 1] = np.uint8(_U48 + v % _U10)


@_jit
def _repr_into(out: NDArray[np.uint8], pos: int, bits: int, p10: NDArray[np.int64],
               pairs: NDArray[np.uint8], inv: NDArray[np.int64], pw: NDArray[np.int64]
               ) -> int:  # pragma: no cover - compiled
    """Write ``repr`` of the double of IEEE bits ``bits`` at ``out[pos:]``; return the end."""
    mantissa = bits & ((1 << 52) - 1)
    exponent = (bits >> 52) & 0x7FF
    if exponent == 0x7FF:
        if mantissa != 0:
            return _put3(out, pos, 110, 97, 110)  # "nan"
        if bits < 0:
            out[pos] = 45  # "-"
            pos += 1
        return _put3(out, pos, 105, 110, 102)  # "inf"
    if bits < 0:
        out[pos] = 45
        pos += 1
    if exponent == 0 and mantissa == 0:
        return _put3(out, pos, 48, 46, 48)  # "0.0"
    value, e = _shortest(mantissa, exponent, inv, pw)
    n = 1
    while n < 18 and value >= p10[n]:
        n += 1
    point = e + n  # the value is 0.d1d2… × 10^point
    if -4 < point <= 16:
        if point <= 0:  # 0.000ddd
            out[pos] = 48
            out[pos + 1] = 46
            pos += 2
            for _ in range(-point):
                out[pos] = 48
                pos += 1
            _digits(out, pos + n, value, n, pairs)
            return pos + n
        if point < n:  # ddd.ddd: the digits one place on, the first `point` moved back
            _digits(out, pos + n + 1, value, n, pairs)
            for k in range(point):
                out[pos + k] = out[pos + k + 1]
            out[pos + point] = 46
            return pos + n + 1
        _digits(out, pos + n, value, n, pairs)  # ddd000.0
        pos += n
        for _ in range(point - n):
            out[pos] = 48
            pos += 1
        out[pos] = 46
        out[pos + 1] = 48
        return pos + 2
    if n > 1:  # d.ddde±XX
        _digits(out, pos + n + 1, value, n, pairs)
        out[pos] = out[pos + 1]
        out[pos + 1] = 46
        pos += n + 1
    else:
        out[pos] = 48 + value
        pos += 1
    exp10 = point - 1
    out[pos] = 101  # "e"
    out[pos + 1] = 45 if exp10 < 0 else 43
    pos += 2
    a = -exp10 if exp10 < 0 else exp10
    if a >= 100:
        out[pos] = 48 + a // 100
        pos += 1
    out[pos] = 48 + (a // 10) % 10
    out[pos + 1] = 48 + a % 10
    return pos + 2


@numba.njit(cache=True, nogil=True)
def _csv_bytes(bits: NDArray[np.int64], out: NDArray[np.uint8], p10: NDArray[np.int64],
               pairs: NDArray[np.uint8], inv: NDArray[np.int64], pw: NDArray[np.int64]
               ) -> int:  # pragma: no cover - compiled
    """The CSV rows of a table of doubles (their IEEE bits, shape (n, m)) into ``out``;
    returns the number of bytes written."""
    pos = 0
    for r in range(bits.shape[0]):
        for c in range(bits.shape[1]):
            if c:
                out[pos] = 44  # ","
                pos += 1
            pos = _repr_into(out, pos, bits[r, c], p10, pairs, inv, pw)
        out[pos] = 10  # "\n"
        pos += 1
    return pos


MAX_REPR = 24
"""The longest ``repr`` of a float (``-2.2250738585072014e-308``)."""


def csv_text(table: NDArray[np.float64]) -> str:
    """The rows of a 2-D float table as CSV lines: each value ``repr(float(v))``, separated
    by ``,``, each row ending in ``\\n`` (``""`` for no rows)."""
    bits = np.ascontiguousarray(table, dtype=np.float64).view(np.int64)
    if bits.ndim != 2:
        raise ValueError("csv_text takes a 2-D table")
    out = np.empty(bits.shape[0] * (bits.shape[1] * (MAX_REPR + 1) + 1), dtype=np.uint8)
    n = _csv_bytes(bits, out, _POW10, _PAIRS, _INV_TABLE, _POW_TABLE)
    return out[:n].tobytes().decode("ascii")

