"""The truth plant's integration kernel: fixed-step RK4 with floor and wheel effects.

:func:`advance` (numba, ``cache=True``) integrates the platform over a run of physics steps
with the input given per step (held within a step). It evaluates the single definition of the
dynamics, :func:`flatfloor.model.dynamics.state_derivative`, compiled by numba, and adds:

- the floor: at each of the three air-bearing pads a force −(m g / 3) ∇h, so a non-uniform
  slope also makes a torque; or, with a single contact, −m g ∇h at the centre (the paper's
  model: no floor torque);
- the wheel: the motor torque clipped to its limit, no torque that would drive the wheel past
  its speed limit, and viscous plus (smoothed) Coulomb bearing friction, which acts between
  wheel and body;
- optionally (the truth plant's fidelity effects, arguments ``loads``, ``extra``, ``motor``):
  each pad's own share of the weight (a centre of mass off the centre), the wheel motor's
  first-order lag (its torque an eighth RK4 state), and the air bearings' constant and viscous
  residual force and torque. Without them numba compiles the kernel without their code (the
  ``is None`` branches are pruned), so the fast path is unchanged.

The state integrated is that of the centre of mass, with the contacts' and thrusters' lever
arms from it.

:func:`advance_reference` is the same model written with numpy and the numpy floor, used to
check the kernel.

How the kernel is fast
----------------------
- The floor is evaluated at every RK4 stage at the stage's pad positions, from each pad's
  *cell polynomial*: the bicubic spline of the pad's map cell in the power basis
  (:func:`flatfloor.sim.floor._cell_slope_poly`), cached while the pad stays in that cell and
  evaluated by Horner's rule (22 fused multiply-adds for the gradient). The same function as
  :meth:`FloorMap.gradient`, to rounding; the numbers at a point depend only on the point.
- Up to four pads are evaluated together in the lanes of a 4 × float64 vector (:data:`F64x4`,
  a small set of numba intrinsics). When a pad has left its cached cell (or the map) the
  stage falls back to the scalar path (:func:`_pad_force`), which performs the same
  operations, lane for lane, so the two paths give the same bits.
- Arrays are only handed to inlined helpers that are branch-free, or on the rare slow path:
  numba reference-counts (atomically) the arrays passed to an inlined helper with branches at
  every call, which used to cost more than the whole step.
- ``a·b + c`` is fused (``llvm.fma``, :func:`_fma`) in the floor and the RK4 updates: one
  rounding instead of two, the same bits on every machine.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from llvmlite import ir as llvm_ir
from numba.core import cgutils, types
from numba.extending import intrinsic, models, register_model
from numpy.typing import NDArray

from flatfloor.model import dynamics as _dyn
from flatfloor.model.platform import STANDARD_GRAVITY, Platform
from flatfloor.sim import floor as _floor
from flatfloor.sim.floor import CELL_POLY_SIZE, FloorMap

COULOMB_SMOOTHING = 0.01
"""Wheel speed [rad/s] over which Coulomb friction ramps up (tanh), avoiding chattering."""

TANH_SATURATED = 22.0
"""|z| from which ``tanh z`` is ±1 exactly in double precision (libm returns ±1 there too);
the wheel friction skips the library call beyond it."""

LANES = 4
"""Pads evaluated together in one :data:`F64x4` vector."""

_jit_inline = numba.njit(cache=True, inline="always", error_model="numpy")
_f = _jit_inline(_dyn.state_derivative)
_locate = _jit_inline(_floor._cell_locate)
_cell_poly = _jit_inline(_floor._cell_slope_poly)

# The kernel sums the thrusters' body-frame wrench once per step (the input is held within a
# step) and hands the dynamics the reduced input [τ, F_x, F_y, T] with this wrench matrix.
_REDUCED_WRENCH = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# Fused multiply-add and a 4-lane float64 vector for numba (intrinsics: numba code only)
# --------------------------------------------------------------------------------------------

_DBL = llvm_ir.DoubleType()
_VEC = llvm_ir.VectorType(_DBL, LANES)
_I32 = llvm_ir.IntType(32)
_SPLAT_MASK = llvm_ir.Constant(llvm_ir.VectorType(_I32, LANES), [0] * LANES)  # lane 0 everywhere


class _F64x4Type(types.Type):
    """Numba type of four float64 lanes held in an LLVM vector ``<4 x double>``."""

    def __init__(self) -> None:
        super().__init__(name="F64x4")


F64x4 = _F64x4Type()
"""The numba type of a 4 × float64 vector (a value, like a float; lanes 0..3)."""


@register_model(_F64x4Type)
class _F64x4Model(models.PrimitiveModel):
    """:data:`F64x4` is passed and stored as the LLVM vector itself."""

    def __init__(self, dmm: Any, fe_type: Any) -> None:
        super().__init__(dmm, fe_type, _VEC)


def _fma_fn(builder: Any, ty: Any, name: str) -> Any:
    """The LLVM fused multiply-add intrinsic ``name`` of type ``ty`` (scalar or vector)."""
    return cgutils.get_or_insert_function(
        builder.module, llvm_ir.FunctionType(ty, [ty, ty, ty]), name
    )


@intrinsic
def _fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:  # pragma: no cover - compiled
    """``a·b + c`` [float64] with a single rounding (``llvm.fma``: the FMA instruction, or
    libm's correctly rounded ``fma`` where there is none, so the same bits on every machine)."""
    if not all(isinstance(v, types.Float) for v in (a, b, c)):
        return None
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.call(_fma_fn(builder, _DBL, "llvm.fma.f64"), args)

    return sig, codegen


@intrinsic
def _v_fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:  # pragma: no cover - compiled
    """Lane-wise :func:`_fma` of three :data:`F64x4`."""
    if not all(v == F64x4 for v in (a, b, c)):
        return None
    sig = F64x4(F64x4, F64x4, F64x4)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.call(_fma_fn(builder, _VEC, "llvm.fma.v4f64"), args)

    return sig, codegen


def _v_binop(op: str, doc: str) -> Any:
    """A lane-wise IEEE operation ``op`` ('fadd', 'fsub', 'fmul') on two :data:`F64x4`."""

    def typer(typingctx: Any, a: Any, b: Any) -> Any:  # pragma: no cover - compiled
        if a != F64x4 or b != F64x4:
            return None

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return getattr(builder, op)(args[0], args[1])

        return F64x4(F64x4, F64x4), codegen

    typer.__name__ = f"_v_{op[1:]}"
    typer.__doc__ = doc
    return intrinsic(typer)


_v_add = _v_binop("fadd", "Lane-wise a + b of two F64x4.")
_v_sub = _v_binop("fsub", "Lane-wise a − b of two F64x4.")
_v_mul = _v_binop("fmul", "Lane-wise a · b of two F64x4.")


@intrinsic
def _v_neg(typingctx: Any, a: Any) -> Any:  # pragma: no cover - compiled
    """Lane-wise −a (exact) of an :data:`F64x4`."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fneg(args[0])

    return F64x4(F64x4), codegen


@intrinsic
def _v_splat(typingctx: Any, x: Any) -> Any:  # pragma: no cover - compiled
    """The :data:`F64x4` with ``x`` [float64] in every lane."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        v = builder.insert_element(llvm_ir.Constant(_VEC, None), args[0], _I32(0))
        return builder.shuffle_vector(v, llvm_ir.Constant(_VEC, None), _SPLAT_MASK)

    return F64x4(types.float64), codegen


@intrinsic
def _v_load(typingctx: Any, a: Any, r: Any) -> Any:  # pragma: no cover - compiled
    """``a[r, 0:4]`` as an :data:`F64x4`; ``a`` a C-contiguous 2-D float64 array with at least
    4 columns (not checked), ``r`` a row index (0 ≤ r < rows, not checked)."""
    if not (isinstance(a, types.Array) and a.ndim == 2 and a.layout == "C"):
        return None
    if a.dtype != types.float64 or not isinstance(r, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        cols = builder.extract_value(ary.shape, 1)
        row = context.cast(builder, args[1], signature.args[1], types.intp)
        ptr = builder.gep(ary.data, [builder.mul(row, cols)], inbounds=True)
        return builder.load(builder.bitcast(ptr, _VEC.as_pointer()), align=8)

    return F64x4(a, r), codegen


@intrinsic
def _v_in_cell(typingctx: Any, t: Any, s: Any, n: Any) -> Any:  # pragma: no cover - compiled
    """True if 0 ≤ t < 1 and 0 ≤ s < 1 in each of the lanes 0..n−1 (NaN fails; lanes ≥ n are
    not looked at)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        tv, sv, nn = args
        zero = llvm_ir.Constant(_VEC, [0.0] * LANES)
        one = llvm_ir.Constant(_VEC, [1.0] * LANES)
        ok = builder.and_(builder.fcmp_ordered(">=", tv, zero), builder.fcmp_ordered("<", tv, one))
        ok = builder.and_(ok, builder.fcmp_ordered(">=", sv, zero))
        ok = builder.and_(ok, builder.fcmp_ordered("<", sv, one))
        i64v = llvm_ir.VectorType(llvm_ir.IntType(64), LANES)
        lanes = llvm_ir.Constant(i64v, list(range(LANES)))
        nv = builder.insert_element(llvm_ir.Constant(i64v, None), nn, _I32(0))
        nv = builder.shuffle_vector(nv, llvm_ir.Constant(i64v, None), _SPLAT_MASK)
        ok = builder.or_(ok, builder.icmp_signed(">=", lanes, nv))
        bits = builder.bitcast(ok, llvm_ir.IntType(LANES))
        return builder.icmp_unsigned("==", bits, llvm_ir.Constant(llvm_ir.IntType(LANES), -1))

    return types.boolean(F64x4, F64x4, types.int64), codegen


@intrinsic
def _v_sum(typingctx: Any, v: Any, n: Any) -> Any:  # pragma: no cover - compiled
    """``((v0 + v1) + v2) + v3`` with the lanes ≥ n replaced by −0.0 (which leaves any sum
    unchanged): the sum of lanes 0..n−1 in order, the same bits as ``acc = −0.0; acc += v_i``
    over them."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        vec, nn = args
        acc = None
        for lane in range(LANES):
            x = builder.extract_element(vec, _I32(lane))
            if lane > 0:
                idle = builder.icmp_signed("<=", nn, llvm_ir.Constant(nn.type, lane))
                x = builder.select(idle, llvm_ir.Constant(_DBL, -0.0), x)
                acc = builder.fadd(acc, x)
            else:
                acc = x
        return acc

    return types.float64(F64x4, types.int64), codegen


# --------------------------------------------------------------------------------------------
# Wheel, rotation, floor
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always", error_model="numpy")
def wheel_torque(
    tau_cmd: float, w: float, torque_limit: float, speed_limit: float, visc: float, coul: float
) -> tuple[float, float, bool]:
    """Effective motor torque, bearing friction torque on the wheel [N m] and whether the
    wheel's speed limit withheld the command."""
    tau = min(max(tau_cmd, -torque_limit), torque_limit)
    saturated = False
    if (w >= speed_limit and tau > 0.0) or (w <= -speed_limit and tau < 0.0):
        tau = 0.0
        saturated = True
    friction = -visc * w
    if coul > 0.0:
        z = w / COULOMB_SMOOTHING
        friction -= coul * (math.copysign(1.0, z) if abs(z) >= TANH_SATURATED else math.tanh(z))
    return tau, friction, saturated


# Taylor coefficients of sin δ = δ (1 + S3 δ² + S5 δ⁴ + S7 δ⁶) and cos δ = 1 + C2 δ² + C4 δ⁴ +
# C6 δ⁶ (multiplications by these constants, not divisions: a division is ~4× the latency).
_S3 = -1.0 / 6.0
_S5 = 1.0 / 120.0
_S7 = -1.0 / 5040.0
_C2 = -0.5
_C4 = 1.0 / 24.0
_C6 = -1.0 / 720.0


@numba.njit(cache=True, inline="always", error_model="numpy")
def _rotate(s: float, c: float, delta: float) -> tuple[float, float]:
    """(sin, cos) of θ + δ from those of θ. For the small δ of a stage (|δ| < 0.01 rad) the
    truncated Taylor series of sin δ (to δ⁷) and cos δ (to δ⁶) is exact to double precision
    (the omitted terms are < 3e-21 relative) and saves the library calls; larger δ falls back
    to them."""
    if abs(delta) < 0.01:
        d2 = delta * delta
        sd = _fma(delta * d2, _fma(d2, _fma(d2, _S7, _S5), _S3), delta)
        cd = _fma(d2, _fma(d2, _fma(d2, _C6, _C4), _C2), 1.0)
    else:
        sd = math.sin(delta)
        cd = math.cos(delta)
    return _fma(s, cd, c * sd), _fma(c, cd, -s * sd)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _refresh(
    coeffs: NDArray[np.float64],
    kx: int,
    ky: int,
    gu: float,
    gv: float,
    cells: NDArray[np.float64],
    poly: NDArray[np.float64],
    i: int,
) -> None:
    """Cache contact ``i``'s cell: the polynomial of cell (kx, ky) into ``poly[:, i]`` (shape
    (24, L), :func:`flatfloor.sim.floor._cell_slope_poly` with scales ``gu``, ``gv``) and the
    cell into ``cells[:, i]`` (shape (2, L), float64: kx, ky; NaN for none yet)."""
    _cell_poly(coeffs, kx, ky, gu, gv, poly, i)
    cells[0, i] = kx
    cells[1, i] = ky


@numba.njit(cache=True, inline="always", error_model="numpy")
def _poly_slope(poly: NDArray[np.float64], i: int, t: float, s: float) -> tuple[float, float]:
    """``(gu·∂h/∂u, gv·∂h/∂v)`` at in-cell coordinates ``(t, s)`` ∈ [0, 1]² from contact
    ``i``'s cell polynomial ``poly[:, i]`` (shape (24, L)), by Horner's rule with fused
    multiply-adds. No branches."""
    q0 = _fma(t, _fma(t, poly[2, i], poly[1, i]), poly[0, i])
    q1 = _fma(t, _fma(t, poly[5, i], poly[4, i]), poly[3, i])
    q2 = _fma(t, _fma(t, poly[8, i], poly[7, i]), poly[6, i])
    q3 = _fma(t, _fma(t, poly[11, i], poly[10, i]), poly[9, i])
    r0 = _fma(s, _fma(s, poly[14, i], poly[13, i]), poly[12, i])
    r1 = _fma(s, _fma(s, poly[17, i], poly[16, i]), poly[15, i])
    r2 = _fma(s, _fma(s, poly[20, i], poly[19, i]), poly[18, i])
    r3 = _fma(s, _fma(s, poly[23, i], poly[22, i]), poly[21, i])
    return (
        _fma(s, _fma(s, _fma(s, q3, q2), q1), q0),
        _fma(t, _fma(t, _fma(t, r3, r2), r1), r0),
    )


@numba.njit(cache=True, inline="always", error_model="numpy")
def _v_poly_slope(poly: NDArray[np.float64], t: Any, s: Any) -> tuple[Any, Any]:
    """:func:`_poly_slope` of lanes 0..3 at once: ``t``, ``s`` :data:`F64x4`, ``poly`` shape
    (24, 4). The same operations lane for lane, so the same bits. No branches."""
    q0 = _v_fma(t, _v_fma(t, _v_load(poly, 2), _v_load(poly, 1)), _v_load(poly, 0))
    q1 = _v_fma(t, _v_fma(t, _v_load(poly, 5), _v_load(poly, 4)), _v_load(poly, 3))
    q2 = _v_fma(t, _v_fma(t, _v_load(poly, 8), _v_load(poly, 7)), _v_load(poly, 6))
    q3 = _v_fma(t, _v_fma(t, _v_load(poly, 11), _v_load(poly, 10)), _v_load(poly, 9))
    r0 = _v_fma(s, _v_fma(s, _v_load(poly, 14), _v_load(poly, 13)), _v_load(poly, 12))
    r1 = _v_fma(s, _v_fma(s, _v_load(poly, 17), _v_load(poly, 16)), _v_load(poly, 15))
    r2 = _v_fma(s, _v_fma(s, _v_load(poly, 20), _v_load(poly, 19)), _v_load(poly, 18))
    r3 = _v_fma(s, _v_fma(s, _v_load(poly, 23), _v_load(poly, 22)), _v_load(poly, 21))
    return (
        _v_fma(s, _v_fma(s, _v_fma(s, q3, q2), q1), q0),
        _v_fma(t, _v_fma(t, _v_fma(t, r3, r2), r1), r0),
    )


@numba.njit(cache=True, inline="always", error_model="numpy")
def _pad_force(
    i: int,
    bx: float,
    by: float,
    s: float,
    c: float,
    pads_t: NDArray[np.float64],
    cells: NDArray[np.float64],
    poly: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_dx: float,
    inv_dy: float,
    nx: int,
    ny: int,
    gu: float,
    gv: float,
) -> tuple[float, float, float, float]:
    """Scalar path of contact ``i``: ``(f_x, f_y, r_x, r_y)``, the contact's cell-polynomial
    value ``(gu·∂h/∂u, gv·∂h/∂v)`` at its world position and its world-frame offset [m].

    The body is at (bx, by) [m] with heading (sin, cos) = (s, c); the contact's body-frame
    offset is ``pads_t[:, i]`` (shape (2, L)) [m]. Uses the cell cached in ``cells[:, i]`` if
    the point is in it, else locates it (clamped to the map, the component across an edge
    zeroed beyond it) and :func:`_refresh`-es the cache if the cell is another one. The
    arithmetic is that of the vector path of :func:`advance`, lane for lane. Has branches:
    numba reference-counts its array arguments at each call, so it is for the slow path.
    """
    px = pads_t[0, i]
    py = pads_t[1, i]
    rx = _fma(c, px, -s * py)
    ry = _fma(s, px, c * py)
    u = (bx + rx - x0) * inv_dx
    v = (by + ry - y0) * inv_dy
    t = u - cells[0, i]
    w = v - cells[1, i]
    mx = 1.0
    my = 1.0
    if not (t >= 0.0 and t < 1.0 and w >= 0.0 and w < 1.0):
        t, kx, mx = _locate(u, nx)
        w, ky, my = _locate(v, ny)
        if kx != cells[0, i] or ky != cells[1, i]:
            _refresh(coeffs, kx, ky, gu, gv, cells, poly, i)
    du, dv = _poly_slope(poly, i, t, w)
    return mx * du, my * dv, rx, ry


@numba.njit(cache=True, error_model="numpy")
def floor_slopes(
    coeffs: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_dx: float,
    inv_dy: float,
    nx: int,
    ny: int,
    flat: int,
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The floor gradient (∂h/∂x, ∂h/∂y) [m/m] as the kernel evaluates it (the scalar path,
    :func:`_pad_force`, with scales ``inv_dx``, ``inv_dy``), at the points ``(xs[k], ys[k])``
    [m] taken in order through one cache, as one contact moving along them: shape (n, 2).

    For tests against :meth:`FloorMap.gradient`; arguments as :meth:`FloorMap.kernel_args`,
    then ``xs``, ``ys`` of shape (n,).
    """
    out = np.zeros((xs.shape[0], 2))
    if flat:
        return out
    pads_t = np.zeros((2, LANES))  # one contact at the body's origin
    cells = np.full((2, LANES), np.nan)
    poly = np.zeros((CELL_POLY_SIZE, LANES))
    for k in range(xs.shape[0]):
        gx, gy, _, _ = _pad_force(
            0, xs[k], ys[k], 0.0, 1.0, pads_t, cells, poly, coeffs, x0, y0, inv_dx, inv_dy,
            nx, ny, inv_dx, inv_dy,
        )
        out[k, 0] = gx
        out[k, 1] = gy
    return out


@numba.njit(cache=True, error_model="numpy")
def advance(
    x: NDArray[np.float64],
    u_steps: NDArray[np.float64],
    dt: float,
    mass: float,
    inertia: float,
    wheel_inertia: float,
    wrench: NDArray[np.float64],
    torque_limit: float,
    speed_limit: float,
    visc: float,
    coul: float,
    pads: NDArray[np.float64],
    coeffs: NDArray[np.float64],
    x0: float,
    y0: float,
    inv_dx: float,
    inv_dy: float,
    nx: int,
    ny: int,
    flat: int,
    loads: NDArray[np.float64] | None = None,
    extra: NDArray[np.float64] | None = None,
    motor: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], int]:
    """Integrate ``len(u_steps)`` RK4 steps of ``dt`` [s].

    Parameters
    ----------
    x : ndarray, shape (7,) — initial state
    u_steps : ndarray, shape (k, 1 + n) — input of each step: [τ command, thruster forces]
        [N m, N …]
    wrench : ndarray, shape (3, 1 + n) — :attr:`Platform.wrench_matrix`
    pads : ndarray, shape (p, 2), p ≥ 1 — floor contacts, body frame, from the centre of
        mass [m]
    coeffs … flat : :meth:`FloorMap.kernel_args`
    loads, extra, motor : the truth plant's optional effects, given all three or none (none:
        equal shares of the weight, no residual wrench, no motor lag; the fast path):

        - ``loads``, shape (p,): each contact's normal load [N] (its share of m g);
        - ``extra``, shape (6,): [T_m, F_bx, F_by, T_b, c_v, c_ω] — the wheel motor's time
          constant [s] (0: the torque follows its command at once), the air bearings'
          constant body-frame force [N] and torque [N m], and their viscous coefficients
          [N s/m], [N m s/rad];
        - ``motor``, shape (1,): the motor's torque [N m], read at the start and written at
          the end (the lag's state).

    Returns
    -------
    x : ndarray, shape (7,) — state after the steps
    saturated : int — number of steps in which the wheel's speed limit withheld torque

    Notes
    -----
    The four stages of a step run as one loop, so the floor code appears once. At each stage
    the p ≤ 4 pads are evaluated together in the lanes of :data:`F64x4` vectors while all of
    them are in their cached cells; otherwise (and for p > 4) each pad takes the scalar path
    :func:`_pad_force`. Both paths perform the same operations, and the cache only holds a
    function of the cell, so the result does not depend on which path ran, nor on how a run
    is split into calls.
    """
    npads = pads.shape[0]
    vector = npads <= LANES
    width = max(npads, LANES)  # L: columns of the per-contact arrays
    share = mass * STANDARD_GRAVITY / npads
    # per-contact arrays, one column per contact (contact-minor, for the vector loads); the
    # scales make the cell polynomials give the pad force [N] directly
    pads_t = np.zeros((2, width))
    gus = np.zeros(width)
    gvs = np.zeros(width)
    for i in range(npads):
        pads_t[0, i] = pads[i, 0]
        pads_t[1, i] = pads[i, 1]
        if loads is None:
            gus[i] = -share * inv_dx
            gvs[i] = -share * inv_dy
        else:
            gus[i] = -loads[i] * inv_dx
            gvs[i] = -loads[i] * inv_dy
    # the optional effects (see above)
    lag = False
    t_m = bfx = bfy = btz = c_v = c_w = 0.0
    a7 = 0.0
    if extra is not None:
        t_m = extra[0]
        lag = t_m > 0.0
        bfx = extra[1]
        bfy = extra[2]
        btz = extra[3]
        c_v = extra[4]
        c_w = extra[5]
    if motor is not None:
        a7 = motor[0]
    cells = np.full((2, width), np.nan)
    poly = np.zeros((CELL_POLY_SIZE, width))
    vpx = _v_load(pads_t, 0)
    vpy = _v_load(pads_t, 1)
    vx0 = _v_splat(x0)
    vy0 = _v_splat(y0)
    vidx = _v_splat(inv_dx)
    vidy = _v_splat(inv_dy)
    a0, a1, a2, a3, a4, a5, a6 = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    h = 0.5 * dt
    w = dt / 6.0
    saturated = 0
    s0 = math.sin(a2)
    c0 = math.cos(a2)
    for k in range(u_steps.shape[0]):
        fbx = 0.0
        fby = 0.0
        tb = 0.0
        for j in range(1, wrench.shape[1]):
            f = u_steps[k, j]
            fbx += wrench[0, j] * f
            fby += wrench[1, j] * f
            tb += wrench[2, j] * f
        tau_cmd = u_steps[k, 0]
        # stage state b, its (sin, cos) and the weighted sum r = k1 + 2 k2 + 2 k3 + k4
        b0, b1, b2, b3, b4, b5, b6 = a0, a1, a2, a3, a4, a5, a6
        b7 = a7
        sb = s0
        cb = c0
        r0 = r1 = r2 = r3 = r4 = r5 = r6 = r7 = 0.0
        for stage in range(4):
            tau, tw, sat = wheel_torque(tau_cmd, b6, torque_limit, speed_limit, visc, coul)
            if stage == 0 and sat:
                saturated += 1
            d7 = 0.0
            if extra is not None:
                if lag:  # the motor's torque lags its (limited) command
                    d7 = (tau - b7) / t_m
                    tau = b7
            fx = 0.0
            fy = 0.0
            tz = 0.0
            if not flat:
                done = False
                if vector:
                    vs = _v_splat(sb)
                    vc = _v_splat(cb)
                    vrx = _v_fma(vc, vpx, _v_mul(_v_splat(-sb), vpy))
                    vry = _v_fma(vs, vpx, _v_mul(vc, vpy))
                    vu = _v_mul(_v_sub(_v_add(_v_splat(b0), vrx), vx0), vidx)
                    vv = _v_mul(_v_sub(_v_add(_v_splat(b1), vry), vy0), vidy)
                    vt = _v_sub(vu, _v_load(cells, 0))
                    vw = _v_sub(vv, _v_load(cells, 1))
                    if _v_in_cell(vt, vw, npads):
                        vfx, vfy = _v_poly_slope(poly, vt, vw)
                        vtz = _v_fma(vrx, vfy, _v_mul(_v_neg(vry), vfx))
                        fx = _v_sum(vfx, npads)
                        fy = _v_sum(vfy, npads)
                        tz = _v_sum(vtz, npads)
                        done = True
                if not done:
                    fx = -0.0
                    fy = -0.0
                    tz = -0.0
                    for i in range(npads):
                        fpx, fpy, rx, ry = _pad_force(
                            i, b0, b1, sb, cb, pads_t, cells, poly, coeffs, x0, y0, inv_dx,
                            inv_dy, nx, ny, gus[i], gvs[i],
                        )
                        fx += fpx
                        fy += fpy
                        tz += _fma(rx, fpy, -ry * fpx)
            if extra is not None:  # the air bearings' residual force and torque
                fx += cb * bfx - sb * bfy - c_v * b3
                fy += sb * bfx + cb * bfy - c_v * b4
                tz += btz - c_w * b5
            d = _f(
                (b0, b1, b2, b3, b4, b5, b6),
                (tau, fbx, fby, tb),
                sb,
                cb,
                mass,
                inertia,
                wheel_inertia,
                _REDUCED_WRENCH,
                fx,
                fy,
                tz,
                tw,
            )
            wk = 1.0 if stage == 0 or stage == 3 else 2.0
            r0 = _fma(wk, d[0], r0)
            r1 = _fma(wk, d[1], r1)
            r2 = _fma(wk, d[2], r2)
            r3 = _fma(wk, d[3], r3)
            r4 = _fma(wk, d[4], r4)
            r5 = _fma(wk, d[5], r5)
            r6 = _fma(wk, d[6], r6)
            if extra is not None:
                r7 = _fma(wk, d7, r7)
            if stage < 3:
                hs = h if stage < 2 else dt
                b0 = _fma(hs, d[0], a0)
                b1 = _fma(hs, d[1], a1)
                b2 = _fma(hs, d[2], a2)
                b3 = _fma(hs, d[3], a3)
                b4 = _fma(hs, d[4], a4)
                b5 = _fma(hs, d[5], a5)
                b6 = _fma(hs, d[6], a6)
                if extra is not None:
                    b7 = _fma(hs, d7, a7)
                sb, cb = _rotate(s0, c0, hs * d[2])
        a0 = _fma(w, r0, a0)
        a1 = _fma(w, r1, a1)
        a2 = _fma(w, r2, a2)
        a3 = _fma(w, r3, a3)
        a4 = _fma(w, r4, a4)
        a5 = _fma(w, r5, a5)
        a6 = _fma(w, r6, a6)
        if extra is not None:
            a7 = _fma(w, r7, a7)
        s0 = math.sin(a2)
        c0 = math.cos(a2)
    if motor is not None:
        motor[0] = a7
    return np.array([a0, a1, a2, a3, a4, a5, a6]), saturated


def contact_points(platform: Platform, contact: str) -> NDArray[np.float64]:
    """Floor contacts in the body frame from the centre of mass, shape (p, 2): the three pads,
    or one contact at the centre of mass (which carries the whole weight, so no torque)."""
    if contact == "single":
        return np.zeros((1, 2))
    pads = platform.pad_positions()
    if platform.com_offset.any():
        pads = pads - platform.com_offset
    return np.ascontiguousarray(pads)


def contact_loads(platform: Platform, contact: str, mass: float) -> NDArray[np.float64]:
    """The normal load of each contact of :func:`contact_points` [N], shape (p,), for the
    mass ``mass`` [kg]: the weight at the centre of mass shared by the pads' statics
    (:meth:`Platform.pad_loads`), or the whole weight on a single contact."""
    if contact == "single":
        return np.array([mass * STANDARD_GRAVITY])
    return platform.pad_loads(mass * STANDARD_GRAVITY)


def contact_wrench(
    x: NDArray[np.float64], pads: NDArray[np.float64], loads: NDArray[np.float64],
    floor: FloorMap,
) -> tuple[float, float, float]:
    """The floor's world-frame force (F_x, F_y) [N] and its torque [N m] about the body point
    at ``x[0:2]`` [m] (heading ``x[2]``): each contact at the body-frame offset ``pads[k]``
    (shape (p, 2), from that point [m]) pushed by ``−loads[k] ∇h`` (``loads`` shape (p,)
    [N]). The numpy form of the kernel's floor model (the kernel takes the point to be the
    centre of mass)."""
    if floor.flat:
        return 0.0, 0.0, 0.0
    c, s = np.cos(x[2]), np.sin(x[2])
    r = pads @ np.array([[c, s], [-s, c]])
    gx, gy = floor.gradient(x[0] + r[:, 0], x[1] + r[:, 1])
    px, py = -loads * np.asarray(gx), -loads * np.asarray(gy)
    return float(px.sum()), float(py.sum()), float(np.sum(r[:, 0] * py - r[:, 1] * px))


def advance_reference(
    x: NDArray[np.float64],
    u_steps: NDArray[np.float64],
    dt: float,
    platform: Platform,
    floor: FloorMap,
    pads: NDArray[np.float64],
    visc: float = 0.0,
    coul: float = 0.0,
    loads: NDArray[np.float64] | None = None,
    extra: NDArray[np.float64] | None = None,
    motor: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Numpy reference of :func:`advance` (slow; for tests and the benchmark's peer), with
    the same optional ``loads``, ``extra`` and ``motor`` (updated in place)."""
    weight = platform.mass * STANDARD_GRAVITY
    share = (np.full(len(pads), weight / len(pads)) if loads is None
             else np.asarray(loads, dtype=float))
    ex = np.zeros(6) if extra is None else np.asarray(extra, dtype=float)
    lag = ex[0] > 0.0

    def f(xx: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        w = xx[6]
        tau = float(np.clip(u[0], -platform.wheel_torque_limit, platform.wheel_torque_limit))
        lim = platform.wheel_speed_limit
        if (w >= lim and tau > 0.0) or (w <= -lim and tau < 0.0):
            tau = 0.0
        d7 = 0.0
        if lag:
            d7 = (tau - xx[7]) / ex[0]
            tau = xx[7]
        friction = -visc * w - coul * np.tanh(w / COULOMB_SMOOTHING)
        c, s = np.cos(xx[2]), np.sin(xx[2])
        fx, fy, tz = contact_wrench(xx, pads, share, floor)
        fx += c * ex[1] - s * ex[2] - ex[4] * xx[3]
        fy += s * ex[1] + c * ex[2] - ex[4] * xx[4]
        tz += ex[3] - ex[5] * xx[5]
        uu = u.copy()
        uu[0] = tau
        return np.append(_dyn.xdot(xx[:7], uu, platform, (fx, fy, tz, friction)), d7)

    xs = np.append(np.array(x, dtype=float), 0.0 if motor is None else motor[0])
    for u in u_steps:
        k1 = f(xs, u)
        k2 = f(xs + 0.5 * dt * k1, u)
        k3 = f(xs + 0.5 * dt * k2, u)
        k4 = f(xs + dt * k3, u)
        xs = xs + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if motor is not None:
        motor[0] = xs[7]
    return xs[:7]
