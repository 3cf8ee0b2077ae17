"""The plan of a run's mission."""

from __future__ import annotations

import time

import numpy as np

from flatfloor.control.planner import Planner
from flatfloor.control.trajectory import Trajectory
from flatfloor.running.description import RunDescription


def plan_mission(desc: RunDescription) -> tuple[Trajectory, float]:
    """Plan the run's mission (one lap of a closed one); return the trajectory and the
    planning wall time [s]. A mission's own trajectory (``Mission.trajectory``) is taken as
    it is. A hold at the end is appended as rest at the last state."""
    m, model = desc.mission, desc.model
    assert m is not None, f"{desc.name} has no mission to plan"
    planner = Planner(model, desc.cfg.planner, desc.cfg.floor.area)
    t0 = time.perf_counter()
    if m.trajectory is not None:  # a plan given whole: followed as it is
        traj = m.trajectory
    elif len(m.states) == 2 and not m.closed:
        traj = planner.plan(m.states[0], m.states[1], m.segment_durations[0],
                            knots=m.knots).trajectory
    else:
        traj = planner.plan_waypoints(m.states, m.segment_durations, knots_per_segment=m.knots,
                                      closed=m.closed).trajectory
    plan_time = time.perf_counter() - t0
    if m.hold_s > 0:
        end = traj.x[-1].copy()
        end[3:6] = 0.0
        t = traj.tf + np.array([0.0, m.hold_s])
        hold = Trajectory.from_knots(t, np.stack([end, end]), np.zeros((2, model.nu)), model)
        traj = Trajectory.concatenate([traj, hold])
    return traj, plan_time
