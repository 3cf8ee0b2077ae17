"""``sysid``: a system-identification manoeuvre, a plan whose inputs are the excitation.

The plan is built as its input: a schedule of phases on the controller's grid (one input
per controller period, constant over it), integrated on the controller's own model
(``platform:``, flat floor) from rest. The tracker delivers it by its feedforward and keeps
the platform on it by its feedback; the run's log (/mocap/pose, /cmd/thrusters, /cmd/wheel,
/wheel/encoder) is what ``flatfloor identify`` estimates the platform from. Two kinds of
phase:

- **open**: a fixed input, the valves named open at full force (every other closed) and a
  wheel torque, or nothing at all (a coast);
- **pilot**: a feedback law on the planned state itself (a gentle PD on position and heading
  toward a minimum-jerk path between stations, the wheel driven back to rest, the wrench
  given by thruster pairs), which brings the platform back after each block of pulses and
  carries it slowly between stations. Its inputs are part of the plan like any other.

The schedule (``scenario.duration``, default and at most :data:`MAX_DURATION_S` s):

1. rest (:data:`REST_S`);
2. blocks of excitation, each at a station and each followed by a slow leg to the next
   station: the stations are spread by arc length over a lawnmower of the central
   :data:`AREA_FRACTION` of ``floor.area`` (three columns), so the floor's slope field is
   seen over the whole of it. The blocks, in the order they are taken:

   - *single*: per opposing pair of thrusters (same wrench, opposite sign), each valve alone
     at full force for :data:`PULSE_LENGTHS_S` (the short schedule: the first two), each
     pulse followed after a coast by its partner's pulse of the same length, which gives the
     momentum back; the order alternates between the two of a pair;
   - *combinations*: 2, 3 and 4 valves at once (pure torque and pure force pairs, a force
     pair with a torque valve, four torque valves, four force valves), each undone by the
     partners of its valves, so the thrust per valve can be told against the number open;
   - *wheel*: torque steps of ± half the torque limit, +T, coast, −2T, coast, +T, so the
     wheel's speed goes up and down through ± τ T / I_w (well inside its limit) and back;
   - *spin*: a torque pair spins the platform up to :data:`SPIN_RATE` (less if the planner's
     angular rate bound is lower), a turn of coasting, and four torque valves stop it (both
     senses): the centripetal terms show a centre-of-mass offset;

   then the full schedule's extra blocks (the third pulse length, the other orders and
   combinations), cycled while the blocks take at most :data:`BLOCK_SHARE` of the time;
3. a last leg and rest at the last station (the pilot settles it).

A shorter ``scenario.duration`` takes fewer blocks (always the minimal set that covers every
kind) and shrinks the lawnmower to what the legs can cover at :data:`LEG_SPEED` m/s. The
planned path is checked against ``floor.area`` (less the platform's radius and
:data:`FLOOR_MARGIN`); a duration or an area that cannot hold the manoeuvre is a one-line
:class:`~flatfloor.errors.ConfigError`. The schedule needs thrusters in opposing pairs (as
the ESA layout has).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from flatfloor.config import Config
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import ConfigError
from flatfloor.model.dynamics import xdot
from flatfloor.model.platform import NX, Platform
from flatfloor.scenarios.base import Mission, TrackingScenario

Array = NDArray[np.float64]

MAX_DURATION_S = 300.0
"""The longest schedule [s] (and the default duration)."""
PULSE_LENGTHS_S = (0.2, 0.5, 1.0)
"""Lengths of the single-valve pulses [s]; the minimal blocks take the first two."""


@dataclass(frozen=True)
class Timing:
    """The pace of the schedule [s]: rest at the start, the pilot's settling at the end
    and after each block, the coast after each pulse, a wheel step's length T, and the
    spin's coast [turns]."""

    rest: float
    end: float
    settle: float
    coast: float
    wheel_step: float
    spin_turns: float


FULL = Timing(rest=3.0, end=8.0, settle=3.0, coast=1.0, wheel_step=2.0, spin_turns=1.0)
"""The pace of a schedule whose minimal blocks take at most :data:`BLOCK_SHARE` of it."""
SHORT = Timing(rest=2.0, end=5.0, settle=2.0, coast=0.5, wheel_step=1.0, spin_turns=0.5)
"""The pace of a shorter one (down to about 55 s)."""
AREA_FRACTION = 0.65
"""The central share of ``floor.area`` the stations' lawnmower spans."""
FLOOR_MARGIN = 0.1
"""Least distance kept from the floor's edge, beyond the platform's radius [m]."""
CRUISE_SPEED = 0.2
"""Highest mean speed of the legs along the lawnmower [m/s] (a shorter run covers less
of it)."""
LEG_ACCELERATION = 0.5
"""The legs accelerate at most this share of what the thrusters can give."""
BLOCK_SHARE = 0.55
"""Most of the duration the excitation blocks take in the full schedule."""
SPIN_RATE = 0.45
"""The spin's rate [rad/s] (at most 0.9 of ``planner.max_angular_rate_deg``)."""
WHEEL_STEP_S = 2.0
"""Length T of a wheel torque step [s]."""
COMBO_MAX_DV = 0.03
"""Largest velocity [m/s] a combination pulse may give (its length is cut to that)."""
COMBO_MAX_DW = 0.35
"""Largest turn rate [rad/s] a combination pulse may give."""
PILOT_OMEGA = 0.6
"""The pilot's position loop: natural frequency [rad/s], critically damped."""
PILOT_OMEGA_THETA = 1.0
"""The pilot's heading loop: natural frequency [rad/s], critically damped."""
PILOT_SPEED = 0.05
"""The pilot's correction of position asks at most this speed [m/s]."""
PILOT_RATE = 0.25
"""The pilot's correction of heading asks at most this turn rate [rad/s]."""
PILOT_WHEEL_RATE = 0.5
"""The pilot drives the wheel's speed to rest at this rate [1/s]."""
EDGE_S = 1e-3
"""A step of the input is a linear ramp over this long before the tick it takes effect at."""
SUBSTEPS = 4
"""Runge–Kutta steps per controller period."""


# ---------------------------------------------------------------------- the schedule


@dataclass(frozen=True)
class Open:
    """Valves ``valves`` open at full force and wheel torque ``tau`` [N m] for ``ticks``."""

    ticks: int
    valves: tuple[int, ...] = ()
    tau: float = 0.0
    kind: str = "coast"


@dataclass(frozen=True)
class Pilot:
    """The pilot for ``ticks`` toward a leg from ``start`` to ``end`` [m], rest to rest (a
    hold where they are the same)."""

    ticks: int
    start: tuple[float, float]
    end: tuple[float, float]
    kind: str = "pilot"
    ramp: float = 0.2


Phase = Open | Pilot


@dataclass
class Block:
    """One block of excitation: its open phases, then the pilot's settling."""

    kind: str
    phases: list[Open] = field(default_factory=list)

    @property
    def ticks(self) -> int:
        return sum(p.ticks for p in self.phases)


def _block_ticks(blocks: list[Block], pace: Timing, h: float) -> int:
    """The ticks of blocks, each with the pilot's settling after it."""
    return sum(b.ticks + _ticks(pace.settle, h) for b in blocks)


def _partners(p: Platform) -> list[int]:
    """The thruster whose wrench is the opposite of each one's (an opposing pair)."""
    w = p.wrench_matrix[:, 1:] * p.forces
    scale = float(np.max(np.abs(w)))
    out = []
    for i in range(p.n_thrusters):
        d = np.max(np.abs(w + w[:, [i]]), axis=0)
        j = int(np.argmin(d))
        if d[j] > 1e-6 * scale or j == i:
            raise ConfigError(f"sysid: thruster {i} has no opposing thruster (same point, "
                              "opposite direction): the manoeuvre needs thrusters in pairs")
        out.append(j)
    return out


def _ticks(seconds: float, h: float) -> int:
    return max(1, round(seconds / h))


def _pulse_pair(first: tuple[int, ...], second: tuple[int, ...], ticks: int, coast: int,
                kind: str) -> list[Open]:
    return [Open(ticks, first, kind=kind), Open(coast), Open(ticks, second, kind=kind),
            Open(coast)]


def _combinations(p: Platform, partners: list[int], h: float, coast: int) -> list[Block]:
    """Blocks of 2, 3 and 4 valves at once, each undone by its valves' partners."""
    w = p.wrench_matrix[:, 1:] * p.forces
    arm = max(float(np.max(np.hypot(p.positions[:, 0], p.positions[:, 1]))), 1e-3)
    n = p.n_thrusters
    fmax = float(np.max(p.forces))

    def wrench(c: tuple[int, ...]) -> Array:
        return w[:, list(c)].sum(axis=1)

    def usable(c: tuple[int, ...]) -> bool:  # no valve with its own partner, none repeated
        return not any(partners[i] in c for i in c)

    def pick(k: int, want: Callable[[Array], bool]) -> list[tuple[int, ...]]:
        """Combinations of k valves with the wrench ``want``s, their partners' left out."""
        found: list[tuple[int, ...]] = []
        for c in itertools.combinations(range(n), k):
            if not usable(c) or not want(wrench(c)):
                continue
            undo = tuple(sorted(partners[i] for i in c))
            if undo in found:
                continue
            found.append(c)
        return found

    def force(v: Array) -> float:
        return float(math.hypot(v[0], v[1]))

    tol = 1e-6 * fmax
    pure_torque = [c for k in (2, 4) for c in pick(k, lambda v: force(v) < tol
                                                  and abs(v[2]) > tol)]
    pure_force = [c for k in (2, 4) for c in pick(k, lambda v: abs(v[2]) < tol * arm
                                                 and force(v) > tol)]
    mixed = pick(3, lambda v: force(v) > tol and abs(v[2]) > tol * arm)
    blocks = []
    for c in pure_torque + pure_force + mixed:
        v = wrench(c)
        limit = min(COMBO_MAX_DV * p.mass / max(force(v), 1e-12),
                    COMBO_MAX_DW * p.inertia / max(abs(v[2]), 1e-12), 0.5)
        ticks = max(2, math.floor(limit / h + 1e-9))
        undo = tuple(sorted(partners[i] for i in c))
        blocks.append(Block(f"combo{len(c)}", _pulse_pair(c, undo, ticks, coast,
                                                          f"combo{len(c)}")))
    return blocks


def _schedule(p: Platform, cfg: Config, h: float, pace: Timing
              ) -> tuple[list[Block], list[Block]]:
    """(the minimal blocks, covering every kind; the full schedule's extra blocks)."""
    partners = _partners(p)
    coast = _ticks(pace.coast, h)
    pairs = sorted({(min(i, j), max(i, j)) for i, j in enumerate(partners)})
    single_min, single_extra = [], []
    for order, lengths, into in ((0, PULSE_LENGTHS_S[:2], single_min),
                                 (1, PULSE_LENGTHS_S[2:], single_extra),
                                 (1, PULSE_LENGTHS_S[:2], single_extra),
                                 (0, PULSE_LENGTHS_S[2:], single_extra)):
        for a, b in pairs:
            first, second = ((a,), (b,)) if order == 0 else ((b,), (a,))
            phases: list[Open] = []
            for k, length in enumerate(lengths):  # the order alternates within a block
                x, y = (first, second) if k % 2 == 0 else (second, first)
                phases += _pulse_pair(x, y, _ticks(length, h), coast, "single")
            into.append(Block("single", phases))
    by_size: dict[str, list[Block]] = {}
    for b in _combinations(p, partners, h, coast):
        by_size.setdefault(b.kind, []).append(b)
    combo_min = [v[0] for _, v in sorted(by_size.items())]
    combo_extra = [b for row in itertools.zip_longest(*(v[1:] for _, v in sorted(
        by_size.items()))) for b in row if b is not None]
    if set(by_size) != {"combo2", "combo3", "combo4"}:
        raise ConfigError("sysid: the thrusters give no combinations of 2, 3 and 4 valves "
                          "that their partners undo")
    tau = 0.5 * p.wheel_torque_limit
    step = _ticks(pace.wheel_step, h)
    peak = tau * step * h / p.wheel_inertia
    if peak > 0.6 * p.wheel_speed_limit:
        step = max(1, math.floor(0.6 * p.wheel_speed_limit * p.wheel_inertia / (tau * h)))
    wheel = [Block("wheel", [Open(step, (), tau, "wheel"), Open(coast * 2),
                             Open(2 * step, (), -tau, "wheel"), Open(coast * 2),
                             Open(step, (), tau, "wheel"), Open(coast)]),
             Block("wheel", [Open(step, (), -tau, "wheel"), Open(coast * 2),
                             Open(2 * step, (), tau, "wheel"), Open(coast * 2),
                             Open(step, (), -tau, "wheel"), Open(coast)])]
    spins = _spins(p, partners, cfg, h, pace)
    minimal = single_min + combo_min + wheel[:1] + spins[:1]
    groups = [single_extra, combo_extra, wheel[1:], spins[1:]]
    extra = [b for row in itertools.zip_longest(*groups) for b in row if b is not None]
    return minimal, extra


def _spins(p: Platform, partners: list[int], cfg: Config, h: float, pace: Timing
           ) -> list[Block]:
    """Spin up by a torque pair, a turn of coast, stop by four torque valves; both senses."""
    w = p.wrench_matrix[:, 1:] * p.forces
    torque = w[2]
    pos = [i for i in range(p.n_thrusters) if torque[i] > 0]
    # a pure torque: the positive-torque valves whose forces cancel, two and four of them
    pair = next((c for c in itertools.combinations(pos, 2)
                 if math.hypot(*w[:2, list(c)].sum(axis=1)) < 1e-6 * float(np.max(p.forces))),
                None)
    four = next((c for c in itertools.combinations(pos, 4)
                 if math.hypot(*w[:2, list(c)].sum(axis=1)) < 1e-6 * float(np.max(p.forces))),
                None)
    if pair is None or four is None:
        raise ConfigError("sysid: the thrusters give no pure torque of two and four valves "
                          "for the spin")
    cap = 0.9 * math.radians(cfg.planner.max_angular_rate_deg)
    t2 = float(torque[list(pair)].sum())
    t4 = float(torque[list(four)].sum())
    down = max(1, min(round(SPIN_RATE * p.inertia / t4 / h),  # four valves stop it…
                      math.floor(cap * p.inertia / t4 / h + 1e-9)))
    up = max(1, round(down * t4 / t2))  # …the pair gives the same momentum (within a tick)
    rate = up * h * t2 / p.inertia
    turn = max(1, round(pace.spin_turns * 2 * math.pi / rate / h))
    blocks = []
    for sign in (1, -1):
        a = pair if sign > 0 else tuple(sorted(partners[i] for i in pair))
        b = tuple(sorted(partners[i] for i in four)) if sign > 0 else four
        blocks.append(Block("spin", [Open(up, a, kind="spin"), Open(turn),
                                     Open(down, b, kind="spin"), Open(_ticks(pace.coast, h))]))
    return blocks


# ---------------------------------------------------------------------- the stations


def _lawnmower(half: Array) -> Array:
    """The corners of a three-column lawnmower over [−half, half], shape (6, 2)."""
    hx, hy = float(half[0]), float(half[1])
    return np.array([(-hx, -hy), (-hx, hy), (0.0, hy), (0.0, -hy), (hx, -hy), (hx, hy)])


def _ramp_share(distance: float, duration: float, a_lim: float) -> float:
    """The least share of a leg's time, from 0.2 to 0.5, its speed may ramp over at each end
    so that it accelerates at most ``a_lim`` [m/s²]: r (1 − r) ≥ 1.875 d / (a T²)."""
    need = 1.875 * distance / (a_lim * duration**2) if duration > 0 else 1.0
    if need >= 0.25:
        return 0.5
    return float(min(0.5, max(0.2, 0.5 - math.sqrt(0.25 - need))))


def _leg(s: float, ramp: float = 0.2) -> tuple[float, float, float]:
    """A rest-to-rest leg at s ∈ [0, 1]: (share of the way, its rate, its acceleration), the
    speed rising and falling smoothly (a minimum-jerk ramp of the speed) over ``ramp`` of
    the time at each end and constant between: less impulse than a minimum-jerk leg."""
    s = min(max(s, 0.0), 1.0)
    vmax = 1.0 / (1.0 - ramp)

    def up(r: float) -> tuple[float, float, float]:  # the ramp from rest, r ∈ [0, ramp]
        q = r / ramp
        pos = vmax * ramp * (2.5 * q**4 - 3 * q**5 + q**6)  # ∫ of the smoothstep below
        rate = vmax * (10 * q**3 - 15 * q**4 + 6 * q**5)
        acc = vmax / ramp * (30 * q**2 - 60 * q**3 + 30 * q**4)
        return pos, rate, acc

    if s <= ramp:
        return up(s)
    if s >= 1.0 - ramp:
        pos, rate, acc = up(1.0 - s)
        return 1.0 - pos, rate, -acc
    return up(ramp)[0] + vmax * (s - ramp), vmax, 0.0


def _min_jerk(s: float) -> tuple[float, float, float]:
    """Minimum-jerk profile at s ∈ [0, 1]: (position share, its rate, its acceleration)."""
    s = min(max(s, 0.0), 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3)


# ---------------------------------------------------------------------- the pilot


class _Allocator:
    """A body wrench to thruster forces (opposing pairs: the positive part of the
    least-norm split goes to whichever of a pair pushes the right way), scaled down as a
    whole when a thruster would exceed its force."""

    def __init__(self, p: Platform, partners: list[int]) -> None:
        self.pinv = np.linalg.pinv(p.wrench_matrix[:, 1:])
        self.partners = partners
        self.forces = np.asarray(p.forces, dtype=float)

    def __call__(self, wrench: Array) -> Array:
        f = self.pinv @ wrench
        g = np.maximum(f - f[self.partners], 0.0)
        over = float(np.max(g / self.forces))
        return g / over if over > 1.0 else g


def _pilot_input(p: Platform, alloc: _Allocator, x: Array, ref: tuple[Array, Array, Array],
                 theta_ref: float) -> Array:
    pos, vel, acc = ref
    k = PILOT_OMEGA
    v = vel + k * (pos - x[0:2]) / 2
    v = vel + (v - vel) * min(1.0, PILOT_SPEED / max(float(np.hypot(*(v - vel))), 1e-12))
    a = acc + 2 * k * (v - x[3:5])
    kt = PILOT_OMEGA_THETA
    rate = min(max(kt * (theta_ref - x[2]) / 2, -PILOT_RATE), PILOT_RATE)
    alpha = 2 * kt * (rate - x[5])
    lim = p.wheel_torque_limit
    tau_w = min(max(-PILOT_WHEEL_RATE * p.wheel_inertia * x[6], -0.3 * lim), 0.3 * lim)
    c, s = math.cos(x[2]), math.sin(x[2])
    force = p.mass * a
    body = np.array([c * force[0] + s * force[1], -s * force[0] + c * force[1],
                     p.inertia * alpha + tau_w])  # the thrusters take the wheel's reaction
    u = np.zeros(p.nu)
    u[0] = tau_w
    u[1:] = alloc(body)
    return u


# ---------------------------------------------------------------------- the plan


@dataclass
class Plan:
    """The manoeuvre: its trajectory and what each controller tick of it is."""

    trajectory: Trajectory
    tick_times: Array
    tick_inputs: Array
    tick_kinds: list[str]
    path: Array
    period_s: float


def _rk4(p: Platform, x: Array, u0: Array, u1: Array, dt: float) -> Array:
    """One Runge–Kutta step over dt with the input linear from u0 to u1."""
    um = 0.5 * (u0 + u1)
    k1 = xdot(x, u0, p)
    k2 = xdot(x + 0.5 * dt * k1, um, p)
    k3 = xdot(x + 0.5 * dt * k2, um, p)
    k4 = xdot(x + dt * k3, u1, p)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _hold(p: Platform, x: Array, u: Array, h: float) -> Array:
    """The state from a tick to EDGE_S before the next, the input ``u`` held."""
    dt = (h - EDGE_S) / SUBSTEPS
    for _ in range(SUBSTEPS):
        x = _rk4(p, x, u, u, dt)
    return x


def build_plan(cfg: Config) -> Plan:
    """The manoeuvre for this config (module docstring).

    Raises
    ------
    ConfigError : a duration or floor that cannot hold it, one line.
    """
    duration = cfg.scenario.duration if cfg.scenario.duration is not None else MAX_DURATION_S
    if duration > MAX_DURATION_S + 1e-9:
        raise ConfigError(f"scenario.duration: {duration:g} s; the sysid manoeuvre lasts at "
                          f"most {MAX_DURATION_S:g} s")
    p = cfg.platform.to_platform()
    h = 1.0 / cfg.controller.rate
    total = round(duration / h)
    pace = FULL
    minimal, extra = _schedule(p, cfg, h, pace)
    if _block_ticks(minimal, pace, h) > BLOCK_SHARE * total:
        pace = SHORT
        minimal, extra = _schedule(p, cfg, h, pace)
    fixed = _ticks(pace.rest, h) + _ticks(pace.end, h)
    need = _block_ticks(minimal, pace, h) + fixed
    if need > total:
        raise ConfigError(f"scenario.duration: {duration:g} s is too short for the sysid "
                          f"manoeuvre: it needs at least {math.ceil(need * h):g} s")
    blocks = list(minimal)
    for b in itertools.islice(itertools.cycle(extra), 4 * len(extra)):
        if _block_ticks([*blocks, b], pace, h) > BLOCK_SHARE * total:
            break
        blocks.append(b)
    spare = total - fixed - _block_ticks(blocks, pace, h)  # the legs'

    # the stations: the lawnmower's corners; the blocks spread over them in turn, a slow
    # leg between one station and the next
    floor_half = np.array(cfg.floor.area, dtype=float) / 2
    room = floor_half - p.radius - FLOOR_MARGIN
    if np.any(room <= 0):
        raise ConfigError(f"floor.area: {cfg.floor.area[0]:g} × {cfg.floor.area[1]:g} m "
                          "leaves no room for the sysid manoeuvre")
    path = _lawnmower(np.minimum(AREA_FRACTION * floor_half, room))
    seg = np.hypot(*np.diff(path, axis=0).T)
    if CRUISE_SPEED * spare * h < seg.sum():
        scale = CRUISE_SPEED * spare * h / float(seg.sum())
        path, seg = path * scale, seg * scale
    a_lim = LEG_ACCELERATION * p.max_acceleration()[0]
    fastest = np.sqrt(4 * 1.875 * seg / a_lim) / h  # the ticks of a leg ramping half its time
    legs = spare * seg / seg.sum()
    if fastest.sum() > 0.9 * spare:  # a smaller lawnmower (a leg's time goes as √length)
        scale = (0.9 * spare / float(fastest.sum())) ** 2
        path, seg, fastest = path * scale, seg * scale, fastest * math.sqrt(scale)
        legs = spare * seg / seg.sum()
    short = legs < fastest
    if short.any():
        rest = ~short
        legs[short] = fastest[short]
        legs[rest] = (spare - fastest[short].sum()) * seg[rest] / seg[rest].sum()
    legs = np.floor(legs).astype(int)
    legs[int(np.argmax(legs))] += spare - int(legs.sum())
    ramps = [_ramp_share(float(d), int(n) * h, a_lim) for d, n in zip(seg, legs, strict=True)]
    at = [min(len(path) - 1, i * len(path) // len(blocks)) for i in range(len(blocks))]

    phases: list[Phase] = [Open(_ticks(pace.rest, h), kind="rest")]
    for g, corner in enumerate(path):
        here = (float(corner[0]), float(corner[1]))
        for b, station in zip(blocks, at, strict=True):
            if station == g:
                phases += b.phases
                phases.append(Pilot(_ticks(pace.settle, h), here, here))
        if g < len(path) - 1 and legs[g] > 0:
            phases.append(Pilot(int(legs[g]), here, (float(path[g + 1, 0]),
                                                     float(path[g + 1, 1])), "leg", ramps[g]))
    last = (float(path[-1, 0]), float(path[-1, 1]))
    phases.append(Pilot(_ticks(pace.end, h), last, last))
    alloc = _Allocator(p, _partners(p))
    x = np.zeros(NX)
    x[0:2] = path[0]
    n = sum(ph.ticks for ph in phases)
    assert n == total, (n, total)
    tick_u = np.zeros((n + 1, p.nu))
    tick_x = np.zeros((n + 1, NX))
    tick_x[0] = x
    edge_x = np.zeros((n, NX))
    kinds: list[str] = []
    fmax = np.asarray(p.forces, dtype=float)

    def open_input(ph: Open) -> Array:
        u = np.zeros(p.nu)
        u[0] = ph.tau
        for v in ph.valves:
            u[1 + v] = fmax[v]
        return u

    # each tick's input is decided on the state EDGE_S before it, where the ramp to it starts
    decide = x
    theta_ref = 0.0
    k = 0
    for ph in phases:
        if isinstance(ph, Pilot):
            theta_ref = 0.5 * math.pi * round(float(decide[2]) / (0.5 * math.pi))
            a, b_ = np.array(ph.start), np.array(ph.end)
            dur = ph.ticks * h
        for j in range(ph.ticks):
            if isinstance(ph, Open):
                u = open_input(ph)
            else:
                share, rate, acc = _leg((j + 1) / ph.ticks, ph.ramp)
                ref = (a + share * (b_ - a), rate / dur * (b_ - a), acc / dur**2 * (b_ - a))
                u = _pilot_input(p, alloc, decide, ref, theta_ref)
            tick_u[k] = u
            kinds.append(ph.kind)
            if k > 0:  # the previous period's last EDGE_S ramps into this input
                tick_x[k] = _rk4(p, edge_x[k - 1], tick_u[k - 1], u, EDGE_S)
            edge_x[k] = decide = _hold(p, tick_x[k], u, h)
            k += 1
    # the plan ends with the last input held to its end
    tick_u[n] = tick_u[n - 1]
    tick_x[n] = _rk4(p, edge_x[n - 1], tick_u[n - 1], tick_u[n], EDGE_S)

    t_ticks = h * np.arange(n + 1)
    t_list, x_list, u_list = [], [], []
    for i in range(n):
        t_list.append(t_ticks[i])
        x_list.append(tick_x[i])
        u_list.append(tick_u[i])
        if not np.array_equal(tick_u[i + 1], tick_u[i]):
            t_list.append(t_ticks[i + 1] - EDGE_S)
            x_list.append(edge_x[i])
            u_list.append(tick_u[i])
    t_list.append(t_ticks[n])
    x_list.append(tick_x[n])
    u_list.append(tick_u[n])
    traj = Trajectory.from_knots(np.array(t_list), np.array(x_list), np.array(u_list), p)
    check_on_floor(traj, cfg, p)
    return Plan(traj, t_ticks[:-1], tick_u[:-1], kinds, path, h)


def check_on_floor(traj: Trajectory, cfg: Config, p: Platform) -> None:
    """The planned path (its knots and the states between them) keeps the platform on the
    floor with :data:`FLOOR_MARGIN`, its wheel within its speed limit.

    Raises
    ------
    ConfigError : one line, where and when it leaves.
    """
    half = np.array(cfg.floor.area, dtype=float) / 2 - p.radius - FLOOR_MARGIN
    t = np.linspace(traj.t0, traj.tf, max(2, int(traj.duration * 20) + 1))
    xs = traj.state(t)
    off = np.flatnonzero((np.abs(xs[:, 0]) > half[0]) | (np.abs(xs[:, 1]) > half[1]))
    if off.size:
        i = int(off[0])
        raise ConfigError(f"floor.area: the sysid manoeuvre leaves the floor at t = {t[i]:.1f} s "
                          f"({xs[i, 0]:.2f}, {xs[i, 1]:.2f}) m (|x| ≤ {half[0]:.2f}, |y| ≤ "
                          f"{half[1]:.2f} m)")
    if float(np.max(np.abs(xs[:, 6]))) > p.wheel_speed_limit:
        raise ConfigError("sysid: the planned wheel speed exceeds platform.wheel_speed_limit")


_CACHE: dict[str, Plan] = {}


def plan_for(cfg: Config) -> Plan:
    """:func:`build_plan`, kept for the config (the run asks for the mission several times)."""
    key = cfg.model_dump_json(include={"platform", "floor", "scenario", "controller",
                                       "planner"})
    plan = _CACHE.get(key)
    if plan is None:
        if len(_CACHE) > 8:
            _CACHE.clear()
        plan = _CACHE[key] = build_plan(cfg)
    return plan


class SysId(TrackingScenario):
    name = "sysid"
    summary = ("system identification: thruster pulses and combinations, wheel steps, spins "
               "and slow legs over the floor, 300 s")

    def mission(self, cfg: Config) -> Mission:
        traj = plan_for(cfg).trajectory
        return Mission(traj.x[[0, -1]].copy(), [traj.duration], False, 0.0, trajectory=traj)


SCENARIO = SysId()
