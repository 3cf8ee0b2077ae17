"""``track``: follow a given trajectory file (``scenario.trajectory_file``).

``flatfloor run track --trajectory FILE`` sets ``scenario.trajectory_file`` to FILE. Two
forms, told apart by the file's suffix (README, "Your own mission"; docs/design.md §5):

- ``FILE.json``: a plan as ``flatfloor plan`` writes it (``t`` (N), ``x`` (N×7), ``u``
  (N×nu), optional ``dx`` (N×7); other keys ignored). It is followed as it is: no planning.
  Its knots must keep the platform on the floor and its inputs within the thrust and wheel
  limits of this config's platform, and a ``dx`` given must be the dynamics of this
  platform at the knots (a plan made for another platform is refused); without ``dx`` it is
  computed from the dynamics. The knot times are shifted to start at 0.
- ``FILE.csv``: a header row ``t,x,y,theta`` or ``t,x,y,theta,vx,vy,omega`` (in any order;
  SI units, radians), then one row per pose. Each row is a waypoint that the planner plans
  through, exactly as a mission file's waypoints (the wheel speed and the inputs the TVLQR
  needs are the planner's, honest to the model; the wheel at rest at every row). Without
  the velocity columns the velocities are derived from the poses: at the inner rows the
  derivative of the poses (``numpy.gradient``, second-order central differences on the
  rows' times, heading unwrapped), the first and last rows at rest. The times are shifted
  to start at 0. Every row is checked like a waypoint (times increasing, on the floor,
  reachable). Every segment is planned on the same number of knots (:func:`csv_knots`):
  one interval per controller period of the shortest segment, 3 to ``planner.knots``, so a
  dense recording costs about 3 ms of planning per row.

Any fault of the file is one line naming the file and the key or line (exit status 2,
nothing created).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor import yaml12
from flatfloor.config import Config
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import ConfigError
from flatfloor.model.platform import NX
from flatfloor.scenarios.base import Mission, TrackingScenario, scenario_file
from flatfloor.scenarios.mission import check_waypoints

Array = NDArray[np.float64]

POSE_COLUMNS = ("t", "x", "y", "theta")
VELOCITY_COLUMNS = ("vx", "vy", "omega")

DX_RTOL = 1e-6
"""How closely a plan's ``dx`` must match this platform's dynamics (relative to the largest
|dx| of its column, plus the same absolute)."""

INPUT_TOL = 1e-6
"""How far beyond its bound a plan's input may be [N, N m] (the solver's rounding)."""


def _array(data: dict[str, Any], key: str, shape: tuple[int, ...], source: str) -> Array:
    try:
        a = np.array(data[key], dtype=float)
    except KeyError:
        raise ConfigError(f"{source}: {key}: missing (a flatfloor plan JSON has t, x, u)") \
            from None
    except (TypeError, ValueError):
        raise ConfigError(f"{source}: {key}: expected an array of numbers") from None
    if a.shape != shape:
        want = " × ".join(str(n) for n in shape)
        raise ConfigError(f"{source}: {key}: expected {want} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{source}: {key}: holds a value that is not a finite number")
    return a


def trajectory_from_json(data: object, cfg: Config, source: str) -> Trajectory:
    """A plan JSON's content (module docstring) as a trajectory from t = 0, checked against
    this config's platform and floor.

    Raises
    ------
    ConfigError : one line naming the file and the key.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a JSON object with t, x, u (a flatfloor plan)")
    model = cfg.platform.to_platform()
    raw_t = data.get("t")
    if raw_t is not None and not isinstance(raw_t, list):
        raise ConfigError(f"{source}: t: expected a list of knot times [s]")
    t = _array(data, "t", (len(raw_t) if isinstance(raw_t, list) else -1,), source)
    n = t.size
    if n < 2:
        raise ConfigError(f"{source}: t: a trajectory needs at least 2 knots, got {n}")
    x = _array(data, "x", (n, NX), source)
    u = _array(data, "u", (n, model.nu), source)
    for k in range(1, n):
        if not t[k] > t[k - 1]:
            raise ConfigError(f"{source}: t.{k}: must be after t.{k - 1} ({t[k - 1]:g} s)")
    half = np.array(cfg.floor.area) / 2 - model.radius
    off = np.flatnonzero((np.abs(x[:, 0]) > half[0]) | (np.abs(x[:, 1]) > half[1]))
    if off.size:
        k = int(off[0])
        raise ConfigError(f"{source}: x.{k}: ({x[k, 0]:g}, {x[k, 1]:g}) m is off the floor "
                          f"(|x| ≤ {half[0]:g} m, |y| ≤ {half[1]:g} m with floor.area)")
    lo = np.concatenate(([-model.wheel_torque_limit], np.zeros(model.nu - 1)))
    hi = np.concatenate(([model.wheel_torque_limit], model.forces))
    bad = np.argwhere((u < lo - INPUT_TOL) | (u > hi + INPUT_TOL))
    if bad.size:
        k, j = (int(v) for v in bad[0])
        what = "the wheel torque" if j == 0 else f"thruster {j - 1}'s force"
        raise ConfigError(f"{source}: u.{k}.{j}: {what} {u[k, j]:g} is outside "
                          f"[{lo[j]:g}, {hi[j]:g}] of this config's platform")
    over = np.flatnonzero(np.abs(x[:, 6]) > model.wheel_speed_limit)
    if over.size:
        k = int(over[0])
        raise ConfigError(f"{source}: x.{k}.6: a wheel speed of {x[k, 6]:g} rad/s beyond the "
                          f"limit {model.wheel_speed_limit:g} rad/s")
    traj = Trajectory.from_knots(t - t[0], x, u, model)
    if "dx" in data:
        dx = _array(data, "dx", (n, NX), source)
        scale = np.max(np.abs(traj.dx), axis=0) + 1.0
        err = np.abs(dx - traj.dx) / scale
        if float(err.max()) > DX_RTOL:
            k, j = (int(v) for v in np.unravel_index(int(np.argmax(err)), err.shape))
            raise ConfigError(
                f"{source}: dx.{k}.{j}: {dx[k, j]:g} is not the dynamics of this config's "
                f"platform at the knot ({traj.dx[k, j]:g}): was it planned for another "
                "platform (platform.* keys)?")
    return traj


def _csv_rows(text: str, source: str) -> tuple[Array, Array, bool]:
    """(times (M,), columns (M, 6) x, y, θ, vx, vy, ω, velocities given?) of a CSV."""
    rows = list(csv.reader(io.StringIO(text)))
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    if not rows:
        raise ConfigError(f"{source}: empty: expected a header row t,x,y,theta[,vx,vy,omega]")
    header = [c.strip() for c in rows[0]]
    with_v = set(header) == set(POSE_COLUMNS + VELOCITY_COLUMNS)
    if len(header) != len(set(header)) or not (with_v or set(header) == set(POSE_COLUMNS)):
        raise ConfigError(f"{source}: line 1: the header {','.join(header)!r} must name the "
                          "columns t,x,y,theta or t,x,y,theta,vx,vy,omega")
    order = [header.index(c) for c in POSE_COLUMNS + (VELOCITY_COLUMNS if with_v else ())]
    values = np.zeros((len(rows) - 1, 7))
    for r, row in enumerate(rows[1:]):
        line = r + 2
        if len(row) != len(header):
            raise ConfigError(f"{source}: line {line}: {len(row)} values for the {len(header)} "
                              "columns of the header")
        for j, col in enumerate(order):
            text_v = row[col].strip()
            try:
                v = float(text_v)
            except ValueError:
                raise ConfigError(f"{source}: line {line} ({header[col]}): {text_v!r} is not a "
                                  "number") from None
            if not math.isfinite(v):
                raise ConfigError(f"{source}: line {line} ({header[col]}): {text_v!r} is not a "
                                  "finite number")
            values[r, j] = v
    if len(values) < 2:
        raise ConfigError(f"{source}: expected at least 2 rows of poses, got {len(values)}")
    return values[:, 0], values[:, 1:], with_v


def mission_from_csv(text: str, cfg: Config, source: str) -> Mission:
    """The mission of a trajectory CSV (module docstring): its rows as waypoints, checked.

    Returns
    -------
    Mission — states (M, 7) at the rows (velocities given or derived, wheel at rest), the
    segment durations between rows [s], not closed, no hold.

    Raises
    ------
    ConfigError : one line naming the file and the line.
    """
    t, cols, with_v = _csv_rows(text, source)

    def label(i: int, key: str | None) -> str:
        return f"line {i + 2}" if key is None else f"line {i + 2} ({key})"

    states = np.zeros((len(t), NX))
    states[:, 0:2] = cols[:, 0:2]
    states[:, 2] = np.unwrap(cols[:, 2])
    for i in range(1, len(t)):  # the check below names the row; np.gradient needs it first
        if not t[i] > t[i - 1]:
            raise ConfigError(f"{source}: {label(i, 't')}: must be after {label(i - 1, 't')} "
                              f"({t[i - 1]:g} s)")
    if with_v:
        states[:, 3:6] = cols[:, 3:6]
    elif len(t) > 2:
        states[:, 3:6] = np.gradient(states[:, 0:3], t, axis=0)
        states[[0, -1], 3:6] = 0.0
    states[:, 2] = cols[:, 2]  # the heading as written: the planner turns the shortest way
    knots = csv_knots(np.diff(t), cfg)
    check_waypoints(t - t[0], states, cfg, source, label, knots)
    return Mission(states, [float(d) for d in np.diff(t)], False, 0.0, knots=knots)


def csv_knots(durations: Array, cfg: Config) -> int:
    """The knots of every segment of a CSV's plan: one interval per controller period of the
    shortest segment, at least 3 knots and at most ``planner.knots`` (rows 0.1 s apart at
    10 Hz: 3 knots; rows 4 s or more apart: ``planner.knots``)."""
    per = math.floor(float(np.min(durations)) * cfg.controller.rate + 1e-9) + 1
    return int(min(cfg.planner.knots, max(3, per)))


def read_trajectory(path: str | Path, cfg: Config) -> Mission:
    """The mission of the trajectory file ``path`` (``.json``: a plan followed as it is;
    ``.csv``: rows planned through); see the module docstring.

    Raises
    ------
    ConfigError : an unknown suffix, or a fault of the file, one line naming it.
    """
    source = str(path)
    suffix = Path(path).suffix.lower()
    if suffix not in (".json", ".csv"):
        raise ConfigError(f"scenario.trajectory_file: {source!r}: expected a .json plan "
                          "(flatfloor plan) or a .csv of t,x,y,theta[,vx,vy,omega]")
    text = yaml12.read_text(path, "trajectory")
    if suffix == ".csv":
        return mission_from_csv(text, cfg, source)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{source}: line {e.lineno}: not JSON ({e.msg})") from None
    traj = trajectory_from_json(data, cfg, source)
    return Mission(traj.x[[0, -1]].copy(), [traj.duration], False, 0.0, trajectory=traj)


class Track(TrackingScenario):
    name = "track"
    summary = "follow a given plan: flatfloor run track --trajectory FILE (.json or .csv)"

    def mission(self, cfg: Config) -> Mission:
        return read_trajectory(scenario_file(cfg, "trajectory_file", self.name, "a trajectory "
                                             "file (flatfloor run track --trajectory FILE)"),
                               cfg)


SCENARIO = Track()
