"""What identification reads of a run's log: the motion capture, the commands, the encoder.

Only what a real platform's recording has is read: ``/mocap/pose`` (a pose, with or without
velocity: the velocity is not used), ``/cmd/thrusters``, ``/cmd/wheel`` and
``/wheel/encoder``, each at its message stamp (when the pose was taken; when the command
took effect), and the ``platform:`` section of the run's configuration (the nominal model:
the thrusters' positions, the wheel's limits) — never the truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flatfloor.errors import ConfigError
from flatfloor.io.mcap_log import LogError, read_log
from flatfloor.messages import topics
from flatfloor.messages.types import MocapPose, ThrusterCommand, WheelCommand, WheelEncoder

NS = 1e-9
WANTED = (topics.MOCAP_POSE, topics.CMD_THRUSTERS, topics.CMD_WHEEL, topics.WHEEL_ENCODER)


@dataclass
class Recording:
    """One log's measurements and commands, times in seconds from the log's first command.

    pose_t : (k,) [s]; pose : (k, 3) x [m], y [m], θ [rad] (unwrapped)
    cmd_t : (c,) [s]; cmd_on : (c, n) bool — valve commands, each held until the next
    wheel_t : (w,) [s]; wheel_tau : (w,) [N m] — motor torque commands, held
    enc_t : (e,) [s]; enc_w : (e,) [rad/s] — wheel speed readings
    config : the run's configuration (its ``platform:``, ``floor:`` sections are read)
    path : where it came from
    """

    pose_t: NDArray[np.float64]
    pose: NDArray[np.float64]
    cmd_t: NDArray[np.float64]
    cmd_on: NDArray[np.bool_]
    wheel_t: NDArray[np.float64]
    wheel_tau: NDArray[np.float64]
    enc_t: NDArray[np.float64]
    enc_w: NDArray[np.float64]
    config: dict[str, Any]
    path: Path

    @property
    def duration_s(self) -> float:
        return float(self.pose_t[-1] - self.pose_t[0]) if len(self.pose_t) else 0.0


def _stamps(messages: Sequence[Any]) -> NDArray[np.float64]:
    return np.array([m.stamp_ns for m in messages], dtype=np.int64)


def load_recording(path: str | Path, config: dict[str, Any] | None = None) -> Recording:
    """Read a log for identification; a one-line :class:`ConfigError` naming what is missing.

    Parameters
    ----------
    path : an MCAP log (``log.mcap`` of a run, or a platform's recording)
    config : the configuration to take the nominal platform from (default: the log's own)
    """
    try:
        log = read_log(path, WANTED)
    except LogError as e:
        raise ConfigError(str(e)) from None
    pose_td = log.first_of(MocapPose, preferred=topics.MOCAP_POSE)
    cmd_td = log.first_of(ThrusterCommand, preferred=topics.CMD_THRUSTERS)
    if pose_td is None or len(pose_td.messages) < 10:
        raise ConfigError(f"{path}: no motion capture (/mocap/pose) to identify from")
    if cmd_td is None or not cmd_td.messages:
        raise ConfigError(f"{path}: no valve commands (/cmd/thrusters) to identify from")
    cfg = config if config is not None else log.config()
    if cfg is None:
        raise ConfigError(f"{path}: the log holds no configuration; give the platform's with "
                          "--config")
    poses = sorted(pose_td.messages, key=lambda m: m.stamp_ns)
    cmds = sorted(cmd_td.messages, key=lambda m: m.stamp_ns)
    t0 = min(poses[0].stamp_ns, cmds[0].stamp_ns)
    pose_ns = _stamps(poses)
    keep = np.concatenate([[True], np.diff(pose_ns) > 0])  # a sample delivered twice: once
    pose = np.array([[float(m.position[0]), float(m.position[1]), float(m.theta)]
                     for m in poses])[keep]
    ok = np.all(np.isfinite(pose), axis=1)
    pose_t = (pose_ns[keep] - t0) * NS
    pose, pose_t = pose[ok], pose_t[ok]
    pose[:, 2] = np.unwrap(pose[:, 2])
    cmd_t = (_stamps(cmds) - t0) * NS
    cmd_on = np.array([np.asarray(m.on, dtype=bool) for m in cmds])
    wheel_td = log.first_of(WheelCommand, preferred=topics.CMD_WHEEL)
    wheels = sorted(wheel_td.messages, key=lambda m: m.stamp_ns) if wheel_td else []
    enc_td = log.first_of(WheelEncoder, preferred=topics.WHEEL_ENCODER)
    encs = sorted(enc_td.messages, key=lambda m: m.stamp_ns) if enc_td else []
    enc_w = np.array([float(m.speed) for m in encs])
    enc_t = (_stamps(encs) - t0) * NS if encs else np.zeros(0)
    good = np.isfinite(enc_w)
    return Recording(
        pose_t=pose_t, pose=pose, cmd_t=cmd_t, cmd_on=cmd_on,
        wheel_t=(_stamps(wheels) - t0) * NS if wheels else np.zeros(0),
        wheel_tau=np.array([float(m.torque) for m in wheels]),
        enc_t=enc_t[good], enc_w=enc_w[good], config=cfg, path=Path(path),
    )
