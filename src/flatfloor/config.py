"""Configuration: YAML files and ``--set`` overrides loaded into typed, validated models.

Sections: ``platform, plant, floor, sensors, controller, planner, modulator, observer,
scenario, sim`` and a top-level ``seed``. Values are SI units and radians, except keys ending
in ``_deg``. Unknown keys and wrong types are errors that name the key.

``plant`` has the keys of ``platform`` (plus model-error keys of its own) and defaults to it:
the truth plant is the controller's platform unless something is overridden.

``controller``, ``modulator`` and ``observer`` name their implementation in ``type``, and their
other keys are that implementation's (:data:`ROLE_TYPES`; a pydantic union discriminated on
``type``): each built-in type has a model of its own (:class:`TrackerConfig`,
:class:`TVLQRConfig`, :class:`WrenchSigmaDeltaConfig`, :class:`SigmaDeltaConfig`,
:class:`PWPFConfig`, :class:`PWMConfig`, :class:`KalmanConfig`), the
keys every type shares in a base (``controller.rate``, ``modulator.min_on`` / ``min_off``); a
plug-in type (``package.module:Class`` or ``path/file.py:Class``) has those shared keys and a
free ``params`` mapping that the plug-in validates. A key of another type is an error naming
the type it belongs to, e.g. ``modulator.pwm_window: not a key of modulator type
'sigma_delta' (it belongs to 'pwm')``. :class:`ControllerConfig`, :class:`ModulatorConfig` and
:class:`ObserverConfig` are the models of the default types.

Loading order: embedded defaults ← each ``--config`` file in turn ← each ``--set`` in turn. A
layer that changes a role's ``type`` drops the keys of the previous type that the new one
does not have (:func:`merge_layer`, :func:`apply_override`): ``--set modulator.type=pwpf``
works over a file written for ``pwm``.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from flatfloor import yaml12
from flatfloor.errors import ConfigError
from flatfloor.model.platform import ESA_LAYOUT, Platform
from flatfloor.paths import check_path

SECTIONS = (
    "platform",
    "plant",
    "floor",
    "sensors",
    "controller",
    "planner",
    "modulator",
    "observer",
    "scenario",
    "sim",
)

TVLQR_TYPE = "flatfloor.control.tvlqr:TVLQR"
TRACKER_TYPE = "flatfloor.control.tracker:Tracker"
"""``controller.type`` of the built-in time-varying LQR (the default)."""

KALMAN_TYPE = "flatfloor.control.observer:KalmanFilter"
"""``observer.type`` of the built-in Kalman filter (the default)."""


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


Finite = Annotated[float, Field(strict=True), AfterValidator(_finite)]
Positive = Annotated[float, Field(strict=True, gt=0), AfterValidator(_finite)]
NonNegative = Annotated[float, Field(strict=True, ge=0), AfterValidator(_finite)]
Int = Annotated[int, Field(strict=True)]
Vec2 = tuple[Finite, Finite]
State7 = tuple[Finite, Finite, Finite, Finite, Finite, Finite, Finite]


class Section(BaseModel):
    """Base of every config section: unknown keys are errors; numbers are never parsed
    from text (every numeric field is strict)."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class ThrusterSpec(Section):
    """One thruster in the body frame."""

    position: Vec2 = Field(description="point of application [m], body frame")
    direction: Vec2 = Field(description="direction of the force on the platform, body frame")
    force: Positive | None = Field(None, description="thrust [N]; default platform.thruster_force")

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v: Vec2) -> Vec2:
        if math.hypot(*v) < 1e-9:
            raise ValueError("direction must not be the zero vector")
        return v


class PlatformConfig(Section):
    """The platform as the controller models it (defaults: the ESA REACSA platform)."""

    mass: Positive = 221.67
    inertia: Positive = Field(12.223, description="whole-system moment of inertia about z [kg m^2]")
    wheel_inertia: Positive = 0.047
    radius: Positive = Field(0.35, description="outer radius of the platform [m]")
    thruster_force: Positive = 10.0
    thruster_arm: Positive = 0.35
    thrusters: list[ThrusterSpec] | None = Field(
        None, description="explicit thruster list; default: the ESA layout from thruster_arm"
    )
    wheel_torque_limit: Positive = 1.44
    wheel_speed_limit: Positive = Field(62.83185307179586, description="[rad/s] (600 rpm)")
    pad_radius: Positive = Field(0.25, description="radius of the three air-bearing pads' circle")
    com_offset: Vec2 = Field(
        (0.0, 0.0), description="centre of mass from the geometric centre (the tracked "
        "point), body frame [m]: the thrusters' torques are about it (the controller's lever "
        "arms; on the plant also the pads' shares of the weight)"
    )

    def thruster_specs(self) -> list[tuple[tuple[float, float], tuple[float, float], float]]:
        """(position [m], unit direction, force [N]) of each thruster, body frame."""
        if self.thrusters is None:
            r = self.thruster_arm
            return [((p[0] * r, p[1] * r), d, self.thruster_force) for p, d in ESA_LAYOUT]
        out = []
        for t in self.thrusters:
            n = math.hypot(*t.direction)
            out.append((
                (float(t.position[0]), float(t.position[1])),
                (t.direction[0] / n, t.direction[1] / n),
                float(t.force if t.force is not None else self.thruster_force),
            ))
        return out

    def to_platform(self) -> Platform:
        """The :class:`~flatfloor.model.platform.Platform` this section describes.

        For a ``plant:`` section the per-thruster force scales, direction (angle) errors and
        position errors are applied to the geometry, and the centre of mass is offset.
        """
        specs = self.thruster_specs()
        pos = np.array([s[0] for s in specs], dtype=float).reshape(-1, 2)
        dirs = np.array([s[1] for s in specs], dtype=float).reshape(-1, 2)
        forces = np.array([s[2] for s in specs], dtype=float)
        scale = getattr(self, "thruster_force_scale", None)
        if scale is not None:
            forces = forces * np.asarray(scale, dtype=float)
        angle = getattr(self, "thruster_angle_error_deg", None)
        if angle is not None:
            a = np.radians(np.asarray(angle, dtype=float))
            c, s = np.cos(a), np.sin(a)
            dirs = np.column_stack(
                (c * dirs[:, 0] - s * dirs[:, 1], s * dirs[:, 0] + c * dirs[:, 1])
            )
        offset = getattr(self, "thruster_position_error", None)
        if offset is not None:
            pos = pos + np.asarray(offset, dtype=float).reshape(-1, 2)
        com = self.com_offset
        return Platform(
            mass=self.mass, inertia=self.inertia, wheel_inertia=self.wheel_inertia,
            radius=self.radius, positions=pos, directions=dirs, forces=forces,
            wheel_torque_limit=self.wheel_torque_limit,
            wheel_speed_limit=self.wheel_speed_limit, pad_radius=self.pad_radius,
            com_offset=np.array(com, dtype=float),
        )


class ThrusterFault(Section):
    """A thruster fault from time ``at`` on: it fails (never fires), sticks open, or recovers."""

    at: NonNegative = Field(description="[s] from the start of the run")
    thruster: Int
    fault: Literal["failed", "stuck_open", "recovered"]


class SensorFault(Section):
    """A motion-capture fault over [start, end] (end default: one sample)."""

    start: NonNegative = Field(description="[s]")
    end: NonNegative | None = Field(None, description="[s]; default: the first sample only")
    fault: Literal["dropout", "nan", "outlier", "latency"]
    magnitude: Finite = Field(
        1.0, description="outlier: position offset [m]; latency: the latency [s]"
    )


class AirBearingConfig(Section):
    """Residual forces of the air bearings on the truth plant (all zero: none)."""

    force: Vec2 = Field(
        (0.0, 0.0), description="constant force, body frame, through the centre of mass [N]"
    )
    torque: Finite = Field(0.0, description="constant torque about the centre of mass [N m]")
    damping: NonNegative = Field(
        0.0, description="viscous force -c v on the centre of mass's velocity [N s/m]"
    )
    angular_damping: NonNegative = Field(
        0.0, description="viscous torque -c dθ/dt on the body [N m s/rad]"
    )


class GasConfig(Section):
    """The thrusters' cold-gas supply: a tank, a regulator with droop, blow-down.

    Off (``enabled: false``, the default) the supply is ideal: every open thruster gives its
    nominal thrust and the plant's mass stays fixed; the tank's keys and ``isp`` still give
    the metrics ``gas_used_kg`` and ``endurance_s``."""

    enabled: Annotated[bool, Field(strict=True)] = Field(
        False, description="the supply acts on the plant: droop, blow-down, mass and inertia"
    )
    isp: Positive = Field(
        60.0, description="specific impulse of the gas [s] (nitrogen cold gas at ambient "
        "back-pressure); gas used = impulse / (isp g0)"
    )
    volume: Positive = Field(0.018, description="tank volume [m^3]")
    fill_pressure: Positive = Field(2.0e7, description="tank pressure when filled [Pa]")
    fill_temperature: Positive = Field(293.15, description="gas temperature when filled [K]")
    gas_constant: Positive = Field(
        296.8, description="specific gas constant [J/(kg K)] (nitrogen); ideal gas"
    )
    law: Literal["isothermal", "adiabatic"] = Field(
        "isothermal", description="tank law: p ∝ m (isothermal) or p ∝ m^gamma (adiabatic)"
    )
    gamma: Annotated[float, Field(strict=True, gt=1), AfterValidator(_finite)] = Field(
        1.4, description="ratio of specific heats (adiabatic law) [-]"
    )
    regulator_pressure: Positive = Field(
        8.0e5, description="regulated pressure with one valve open, at which a thruster "
        "gives its nominal thrust [Pa]"
    )
    droop: NonNegative = Field(
        0.02, description="fall of the regulated pressure per valve open beyond the first, "
        "as a fraction of regulator_pressure [-]"
    )
    empty_pressure: Positive = Field(
        1.0e5, description="tank pressure at which no more gas flows: the tank is empty [Pa]"
    )
    gyration_radius: NonNegative = Field(
        0.2, description="radius of gyration of the gas about the centre of mass [m]: the "
        "inertia falls by (gas used) × radius^2"
    )


class PlantConfig(PlatformConfig):
    """The truth plant: the platform's keys (defaulting to ``platform``) plus model errors.

    ``mass`` is then the mass with the gas tank as filled, and ``inertia`` is about the
    centre of mass (``com_offset`` from the geometric centre)."""

    thruster_force_scale: list[Positive] | None = None
    thruster_angle_error_deg: list[Finite] | None = None
    thruster_position_error: list[Vec2] | None = None
    valve_delay: NonNegative | tuple[NonNegative, NonNegative] = Field(
        0.0, description="valve opening delay, or (opening, closing) delays [s]"
    )
    failed_thrusters: list[Int] = Field(default_factory=list)
    stuck_open_thrusters: list[Int] = Field(default_factory=list)
    wheel_friction_viscous: NonNegative = Field(0.0, description="[N m s/rad]")
    wheel_friction_coulomb: NonNegative = Field(0.0, description="[N m]")
    fault_schedule: list[ThrusterFault] = Field(
        default_factory=list, description="thruster faults during the run"
    )
    wheel_motor_time_constant: NonNegative = Field(
        0.0, description="the wheel motor's torque follows its (limited) command as a "
        "first-order lag with this time constant [s]; 0: at once"
    )
    air_bearing: AirBearingConfig = AirBearingConfig()
    gas: GasConfig = GasConfig()


FLOOR_MAX_SIDE_PX = 2049
"""The finest grid a floor with roughness or joints is sampled on: at most this many points
per side of ``floor.size`` (2049: 4.4 mm over 9 m, 34 MB of spline coefficients)."""

FLOOR_SAMPLES_PER_FEATURE = 4
"""Grid points at least per roughness correlation length and per joint width: the spline of
the samples then follows the feature (a Gaussian correlation sampled 4 times per length keeps
its spectrum to e^-39 at the grid's Nyquist wavenumber)."""


class FloorRoughness(Section):
    """Seeded roughness added to the floor: a stationary Gaussian random field of heights
    with correlation ``rms² · exp(−r² / correlation_length²)`` at a distance r."""

    rms: Positive = Field(description="root-mean-square height of the roughness [m]")
    correlation_length: Positive = Field(
        description="distance at which the heights' correlation falls to 1/e [m]"
    )
    seed: Annotated[int, Field(strict=True, ge=0)] = Field(
        0, description="seed of the field (independent of the run's seed)"
    )


class FloorJoint(Section):
    """A joint between floor panels along the segment ``start`` → ``end`` (world frame,
    seen from above). ``height`` is the floor's rise, positive up: for ``profile: step`` the
    floor on the left of start → end is ``height`` above the floor on its right; for
    ``profile: groove`` the floor on the joint's line is ``height`` above its surroundings
    (a groove has height < 0, a raised seam height > 0). The rise is spread over ``width``
    across the line (a C² profile), and fades out over ``width`` beyond the two ends."""

    start: Vec2 = Field(description="one end of the joint's line (x, y) [m]")
    end: Vec2 = Field(description="the other end (x, y) [m]")
    height: Finite = Field(description="rise of the floor across the joint [m], positive up")
    width: Positive = Field(
        description="width of the transition across the line [m] (about a pad's diameter: "
        "an air bearing averages the floor over its face)"
    )
    profile: Literal["step", "groove"] = Field(
        "step", description="step: one side higher; groove: a dip (or seam) along the line"
    )

    @model_validator(mode="after")
    def _has_length(self) -> FloorJoint:
        if math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1]) < 1e-9:
            raise ValueError("start and end must differ")
        return self


class FloorConfig(Section):
    """The floor: a Gazebo-style height map, or perfectly flat, plus optional seeded
    roughness and joints between panels (both off by default)."""

    map: str = Field("flat", description="'flat', 'default' or a path to a PNG height map")
    size: Positive | Vec2 = Field(9.0, description="side of the map [m], or (x, y) sides")
    height_range: NonNegative = Field(
        0.0008, description="height of a white pixel above a black one [m]"
    )
    area: Vec2 = Field((4.8, 9.0), description="usable floor (x, y) extent, centred [m]")
    contact: Literal["pads", "single"] = "pads"
    roughness: FloorRoughness | None = Field(
        None, description="seeded roughness added to the map (rms [m], correlation_length "
        "[m], seed); default none"
    )
    joints: list[FloorJoint] = Field(
        default_factory=list, description="steps or grooves between floor panels "
        "(start, end [m], height [m], width [m], profile); default none"
    )

    @field_validator("area")
    @classmethod
    def _positive_area(cls, v: Vec2) -> Vec2:
        if min(v) <= 0:
            raise ValueError("both sides must be positive")
        return v

    @model_validator(mode="after")
    def _features_resolvable(self) -> FloorConfig:
        side = max(self.size) if isinstance(self.size, tuple) else self.size
        finest = FLOOR_SAMPLES_PER_FEATURE * side / (FLOOR_MAX_SIDE_PX - 1)
        features = [("roughness.correlation_length", self.roughness.correlation_length)
                    ] if self.roughness is not None else []
        features += [(f"joints.{i}.width", j.width) for i, j in enumerate(self.joints)]
        for key, length in features:
            if length < finest:
                raise ValueError(
                    f"{key} {length!r} m is finer than a {FLOOR_MAX_SIDE_PX}-point grid over "
                    f"{side!r} m resolves: it must be at least {finest:.4g} m")
        return self

    @property
    def featured(self) -> bool:
        """True when roughness or joints are added to the map."""
        return self.roughness is not None or bool(self.joints)


class ImuConfig(Section):
    """A body-frame IMU (gyro and accelerometer), off by default."""

    enabled: Annotated[bool, Field(strict=True)] = False
    rate: Positive = Field(100.0, description="sampling rate [Hz]")
    sigma_gyro: NonNegative = Field(8.7e-4, description="gyro white noise per sample [rad/s]")
    sigma_accel: NonNegative = Field(0.01, description="accelerometer noise per sample [m/s^2]")
    gyro_bias: Finite = Field(0.0, description="initial gyro bias [rad/s]")
    accel_bias: Vec2 = Field((0.0, 0.0), description="initial accelerometer bias (x, y) [m/s^2]")
    gyro_bias_walk: NonNegative = Field(0.0, description="gyro bias random walk [rad/s/sqrt(s)]")
    accel_bias_walk: NonNegative = Field(
        0.0, description="accelerometer bias random walk [m/s^2/sqrt(s)]")


class SensorsConfig(Section):
    """Motion capture, wheel encoder and the optional IMU."""

    rate: Positive = Field(10.0, description="motion-capture rate [Hz]")
    latency: NonNegative = Field(0.0, description="motion-capture latency [s]")
    dropout_probability: Annotated[float, Field(strict=True, ge=0, lt=1)] = 0.0
    sigma_position: NonNegative = 0.005
    sigma_velocity: NonNegative = 0.005
    sigma_angle_deg: NonNegative = 0.5
    sigma_angular_velocity: NonNegative = Field(math.radians(0.5), description="[rad/s]")
    sigma_wheel: NonNegative = Field(0.1, description="wheel encoder noise [rad/s]")
    fault_schedule: list[SensorFault] = Field(
        default_factory=list, description="motion-capture faults during the run"
    )
    marker_offset: Vec2 = Field(
        (0.0, 0.0), description="the point the motion capture tracks, from the geometric "
        "centre, body frame [m]"
    )
    frame_rotation_deg: Finite = Field(
        0.0, description="the capture frame's rotation from the floor frame [deg]: it "
        "reports R(angle) p + frame_offset for a floor point p, heading + angle"
    )
    frame_offset: Vec2 = Field(
        (0.0, 0.0), description="the floor origin in the capture frame [m]"
    )
    imu: ImuConfig = ImuConfig()


class ControllerBase(Section):
    """The keys of the ``controller:`` section whatever its ``type``."""

    type: str = Field(
        description=f"implementation: {TRACKER_TYPE!r} (the built-in tracker, the default), "
        f"{TVLQR_TYPE!r} (the built-in time-varying LQR) or a plug-in "
        "'package.module:Class' / 'path/file.py:Class'"
    )
    rate: Positive = Field(10.0, description="controller rate [Hz]")


class LqrWeightsConfig(ControllerBase):
    """The LQR weights both built-in controllers read: the diagonals of Q, R and Q_f, or
    where ``q`` / ``r`` are not given Bryson's rule, Q_ii = 1 / max_error_i²,
    R_jj = 1 / max_input_j² (:func:`flatfloor.control.tvlqr.bryson_weights`)."""

    q: list[NonNegative] | None = Field(
        None, description="diagonal of Q, 7 values [1/m², 1/m², 1/rad², 1/(m/s)², 1/(m/s)², "
        "1/(rad/s)², 1/(rad/s)²]; default Bryson"
    )
    r: list[NonNegative] | None = Field(
        None, description="diagonal of R, 1 + n values [1/(N m)², 1/N², …]; default Bryson"
    )
    qf: list[NonNegative] | None = Field(
        None, description="diagonal of Q_f, 7 values (units of q); default: the hold "
        "controller's cost-to-go"
    )
    max_position_error: Positive = Field(
        0.02, description="Bryson: acceptable x, y error [m]"
    )
    max_heading_error_deg: Positive = Field(3.0, description="Bryson: acceptable θ error [deg]")
    max_velocity_error: Positive = Field(
        0.05, description="Bryson: acceptable ẋ, ẏ error [m/s]"
    )
    max_angular_rate_error_deg: Positive = Field(
        10.0, description="Bryson: acceptable θ̇ error [deg/s]"
    )
    max_wheel_speed_error: Positive = Field(
        31.4, description="Bryson: acceptable wheel speed error [rad/s] (half the limit)"
    )
    max_thrust: Positive | None = Field(
        None, description="Bryson: per-thruster force scale [N]; default its thrust"
    )
    max_wheel_torque: Positive | None = Field(
        None, description="Bryson: wheel torque scale [N m]; default the torque limit"
    )


class TVLQRConfig(LqrWeightsConfig):
    """``controller:`` of the built-in time-varying LQR (:mod:`flatfloor.control.tvlqr`),
    the paper's tracker: the LQR weights (see :mod:`flatfloor.control.tvlqr` for why these
    values)."""

    type: Literal["flatfloor.control.tvlqr:TVLQR"] = Field(
        TVLQR_TYPE, description="the built-in time-varying LQR"
    )


class TrackerConfig(LqrWeightsConfig):
    """``controller:`` of the built-in tracker (:mod:`flatfloor.control.tracker`), the
    default: a time-varying LQR on the body wrench with the wheel first, a disturbance
    observer fed forward, and feedback on the state the modulator's owed impulse will give.
    Each piece can be turned off; the LQR weights are the TVLQR's keys with a looser
    velocity (see :mod:`flatfloor.control.tracker` for why these values)."""

    type: Literal["flatfloor.control.tracker:Tracker"] = Field(
        TRACKER_TYPE, description="the built-in tracker"
    )
    r: list[NonNegative] | None = Field(
        None, description="diagonal of R: with wheel_first 4 values [1/(N m)², 1/N², 1/N², "
        "1/(N m)²] for (wheel torque, body force x, y, thrusters' torque), else 1 + n values "
        "[1/(N m)², 1/N², …]; default Bryson"
    )
    max_velocity_error: Positive = Field(
        0.1, description="Bryson: acceptable ẋ, ẏ error [m/s]"
    )
    max_thrust: Positive | None = Field(
        None, description="Bryson: force scale [N], of the body force (wheel_first) or of "
        "each thruster; default the thrust of one thruster"
    )
    wheel_first: Annotated[bool, Field(strict=True)] = Field(
        True, description="design on (wheel torque, body force, thrusters' torque) so that the "
        "wheel turns the platform and the thrusters move it"
    )
    max_thruster_torque: Positive = Field(
        1.0, description="wheel_first: Bryson scale of the thrusters' torque [N m], the "
        "price of unloading the wheel with the thrusters"
    )
    disturbance_time_constant: NonNegative = Field(
        5.0, description="disturbance observer: averaging time of the floor's force [s]; "
        "0 turns it off"
    )
    disturbance_torque_time_constant: NonNegative = Field(
        5.0, description="disturbance observer: averaging time of the torque [s]; 0 turns it "
        "off"
    )
    owed_impulse: Annotated[bool, Field(strict=True)] = Field(
        True, description="feed back the state the impulse requested but not yet sent will "
        "give, so that the feedback and the modulator do not both correct the same pulse"
    )
    owed_impulse_time_constant: Positive = Field(
        5.0, description="owed impulse older than this is forgotten [s] (a request the "
        "thrusters could not give)"
    )
    fault_detection: Annotated[bool, Field(strict=True)] = Field(
        True, description="find a thruster that gives no thrust when commanded, isolate it "
        "and re-design the gains on the others"
    )
    replan_horizon: NonNegative = Field(
        5.0, description="receding-horizon re-planning: plan from the estimate to the "
        "mission plan's state this far ahead [s], and track that; 0 turns it off"
    )
    replan_lead: NonNegative = Field(
        0.05, description="re-planning: re-plan when the platform is this far ahead of the "
        "plan along its path [m]; 0: at every replan_period"
    )
    replan_period: Positive = Field(
        1.0, description="re-planning: least time between two re-plans [s]"
    )
    replan_knots: Annotated[int, Field(strict=True, ge=3, le=201)] = Field(
        11, description="re-planning: collocation knots of each re-plan"
    )


class ControllerPluginConfig(ControllerBase):
    """``controller:`` of a plug-in controller (:mod:`flatfloor.control.roles`)."""

    type: str = Field(description="the plug-in: 'package.module:Class' or 'path/file.py:Class'")
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="the plug-in's own settings (units as it documents them); a free mapping "
        "the plug-in validates itself",
    )

    @field_validator("type")
    @classmethod
    def _plugin(cls, v: str) -> str:
        return _check_plugin_type("controller", v)


ControllerConfig = TrackerConfig
"""The ``controller:`` section of the default type (the built-in tracker)."""


MAX_KNOTS = 2001
"""The most knots a plan may have: 2001 knots take ~7 s and 0.5 GB on a 2-core machine (the
NLP grows linearly; 10⁴ knots would take minutes and ~2 GB)."""


class PlannerConfig(Section):
    knots: Annotated[int, Field(strict=True, ge=3, le=MAX_KNOTS)] = 41
    r: list[NonNegative] | None = Field(None, description="diagonal of R; default identity")
    max_speed: Positive = Field(1.0, description="[m/s]")
    max_angular_rate_deg: Positive = Field(30.0, description="[deg/s]")
    tolerance: Positive = 1e-10
    max_iterations: Annotated[int, Field(strict=True, ge=1)] = 500


class ModulatorBase(Section):
    """The keys of the ``modulator:`` section whatever its ``type``: the valves' minimum on
    and off times, which every modulator honours."""

    type: str = Field(
        description="implementation: wrench_sigma_delta | sigma_delta | pwpf | pwm (built-in) "
        "or a plug-in "
        "'package.module:Class' / 'path/file.py:Class'"
    )
    min_on: NonNegative = Field(0.1, description="valve minimum on time [s]")
    min_off: NonNegative = Field(0.2, description="valve minimum off time [s]")


class SigmaDeltaConfig(ModulatorBase):
    """``modulator:`` of the built-in Σ∆ modulator (the paper's): no keys of its own."""

    type: Literal["sigma_delta", "flatfloor.control.modulators:SigmaDelta"] = Field(
        "sigma_delta", description="Σ∆ modulation of the accumulated impulse error"
    )


class PWPFConfig(ModulatorBase):
    """``modulator:`` of the built-in PWPF modulator: a first-order filter
    K_m / (τ_m s + 1) on the normalised error (request / f̄ − valve), and a Schmitt trigger
    on at ``pwpf_on``, off at ``pwpf_off``."""

    type: Literal["pwpf", "flatfloor.control.modulators:PWPF"] = Field(
        "pwpf", description="pulse-width pulse-frequency modulation"
    )
    pwpf_gain: Positive = Field(16.0, description="filter gain K_m [-]")
    pwpf_time_constant: Positive = Field(1.0, description="filter time constant τ_m [s]")
    pwpf_on: Positive = Field(
        0.5, description="Schmitt trigger on threshold [-] (filter output, of request / f̄)"
    )
    pwpf_off: NonNegative = Field(
        0.1, description="Schmitt trigger off threshold [-]; below pwpf_on"
    )


class PWMConfig(ModulatorBase):
    """``modulator:`` of the built-in PWM modulator: the duty cycle request / f̄ over a
    fixed window, on first then off."""

    type: Literal["pwm", "flatfloor.control.modulators:PWM"] = Field(
        "pwm", description="pulse-width modulation over a fixed window"
    )
    pwm_window: Positive = Field(1.0, description="PWM window [s]")


class WrenchSigmaDeltaConfig(ModulatorBase):
    """``modulator:`` of the built-in wrench Σ∆ modulator (the default,
    :class:`~flatfloor.control.modulators.WrenchSigmaDelta`): the impulse owed on the body's
    force and torque, and each period the set of valves (and the wheel torque) that leaves
    the least owed, with a price on opening a valve and on gas."""

    type: Literal["wrench_sigma_delta", "flatfloor.control.modulators:WrenchSigmaDelta"] = Field(
        "wrench_sigma_delta", description="Σ∆ modulation of the body wrench, valves chosen "
        "together with the wheel"
    )
    firing_cost: NonNegative = Field(
        1.5, description="price of opening a valve, in squared pulses of owed force "
        "impulse [-]: a pulse starts when about (1 + firing_cost) / 2 pulses are owed"
    )
    fuel_cost: NonNegative = Field(
        0.0, description="price of a pulse of gas, in squared pulses [-]"
    )
    body_torque_scale: Positive = Field(
        1.0, description="owed torque impulse that costs as much as one owed force pulse "
        "[N m s]: larger lets one thruster fire alone, its torque taken by the wheel"
    )
    thruster_torque_scale: Positive = Field(
        1.0, description="owed thrusters' torque impulse (the wheel's unloading) that costs "
        "as much as one owed force pulse [N m s]"
    )


class ModulatorPluginConfig(ModulatorBase):
    """``modulator:`` of a plug-in modulator (:mod:`flatfloor.control.roles`)."""

    type: str = Field(description="the plug-in: 'package.module:Class' or 'path/file.py:Class'")
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="the plug-in's own settings (units as it documents them); a free mapping "
        "the plug-in validates itself",
    )

    @field_validator("type")
    @classmethod
    def _plugin(cls, v: str) -> str:
        return _check_plugin_type("modulator", v)


ModulatorConfig = WrenchSigmaDeltaConfig
"""The ``modulator:`` section of the default type (the built-in wrench Σ∆ modulator)."""


class ObserverBase(Section):
    """The keys of the ``observer:`` section whatever its ``type``."""

    type: str = Field(
        description=f"implementation: {KALMAN_TYPE!r} (the built-in Kalman filter) or a "
        "plug-in 'package.module:Class' / 'path/file.py:Class'"
    )


class KalmanConfig(ObserverBase):
    """``observer:`` of the built-in Kalman filter (:mod:`flatfloor.control.observer`), the
    default. The process-noise keys are one-sigma values of disturbances held constant over
    each controller period."""

    type: Literal["flatfloor.control.observer:KalmanFilter"] = Field(
        KALMAN_TYPE, description="the built-in Kalman filter"
    )
    accel_noise: NonNegative = Field(
        0.01, description="unmodelled world-frame acceleration, e.g. floor slope [m/s^2]"
    )
    angular_accel_noise: NonNegative = Field(
        0.001, description="unmodelled angular acceleration of the body [rad/s^2]"
    )
    thruster_force_error: NonNegative = Field(
        0.05, description="force error of an open thruster, relative to its commanded force "
        "[-]"
    )
    wheel_torque_noise: NonNegative = Field(
        0.005, description="wheel torque error: friction, motor constant [N m]"
    )
    gate_probability: Annotated[float, Field(strict=True, gt=0, lt=1)] = Field(
        1e-6, description="chance that the chi-square gate rejects a good measurement [-]"
    )
    soft_gate: Annotated[float, Field(strict=True, ge=1)] = Field(
        10.0,
        description="a measurement beyond the gate but within soft_gate × the gate is fused "
        "with the prediction's covariance inflated to match it (model mismatch, e.g. a failed "
        "thruster); beyond, it is rejected (outlier). 1: reject everything beyond the gate "
        "[-]",
    )
    history: Positive = Field(
        1.0, description="oldest measurement age (latency) that can still be fused [s]"
    )
    max_rejections: Annotated[int, Field(strict=True, ge=0)] = Field(
        10,
        description="re-initialise from the measurements after this many consecutive "
        "finite ones are gated out (0: never) [measurements]",
    )


class ObserverPluginConfig(ObserverBase):
    """``observer:`` of a plug-in observer (:mod:`flatfloor.control.roles`)."""

    type: str = Field(description="the plug-in: 'package.module:Class' or 'path/file.py:Class'")
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="the plug-in's own settings (units as it documents them); a free mapping "
        "the plug-in validates itself",
    )

    @field_validator("type")
    @classmethod
    def _plugin(cls, v: str) -> str:
        return _check_plugin_type("observer", v)


ObserverConfig = KalmanConfig
"""The ``observer:`` section of the default type (the built-in Kalman filter)."""


# ----------------------------------------------------------------------------- role types

PLUGIN_TAG = "plug-in"
"""The tag of a plug-in's section among a role's models (built-ins are tagged by name)."""

_PLUGIN_SPEC = re.compile(r"^[^:]+:[A-Za-z_][A-Za-z0-9_]*$")
"""``module:Class`` or ``path/file.py:Class`` (as :func:`flatfloor.control.roles.resolve`
reads it)."""

_PLUGIN_FORMS = "'package.module:Class' / 'path/file.py:Class'"


@dataclass(frozen=True)
class RoleTypes:
    """The implementations the section of a replaceable role can name in its ``type``.

    Attributes
    ----------
    section : the role and its config section ("controller", "modulator", "observer")
    builtin : the model of each built-in implementation, the default first; the values its
        ``type`` may take are the model's names (the first is the one messages use; another,
        e.g. a built-in modulator's class path, names the same implementation)
    plugin : the model of a plug-in's section (``type: module:Class``, free ``params``)
    """

    section: str
    builtin: tuple[type[Section], ...]
    plugin: type[Section]

    @staticmethod
    def names_of(model: type[Section]) -> tuple[str, ...]:
        """The ``type`` values of a built-in model (its ``Literal``)."""
        return tuple(get_args(model.model_fields["type"].annotation))

    @property
    def default(self) -> str:
        """The type of a section that names none."""
        return self.names_of(self.builtin[0])[0]

    @property
    def names(self) -> list[str]:
        """Each built-in implementation by the name messages use."""
        return [self.names_of(m)[0] for m in self.builtin]

    @property
    def models(self) -> dict[str, type[Section]]:
        """Each model by its tag: a built-in's name, or :data:`PLUGIN_TAG`."""
        return {**{self.names_of(m)[0]: m for m in self.builtin}, PLUGIN_TAG: self.plugin}

    def tag(self, type_name: object) -> str:
        """The tag of the model that validates a section of ``type: type_name``: the
        built-in's, else the plug-in's (whose ``type`` validator rejects what is not a
        ``module:Class``)."""
        for m in self.builtin:
            if type_name in self.names_of(m):
                return self.names_of(m)[0]
        return PLUGIN_TAG

    def keys(self) -> list[str]:
        """Every key of the section, whatever its type (in the order of the models)."""
        return list(dict.fromkeys(k for m in self.models.values() for k in m.model_fields))

    def owners(self, key: str) -> list[str]:
        """The tags of the types that have ``key``."""
        return [t for t, m in self.models.items() if key in m.model_fields]

    def validate(self, data: dict[str, Any]) -> Section:
        """A mapping of this section's keys as the model of the type it names (default
        :attr:`default`).

        Raises
        ------
        pydantic.ValidationError : a key or value that the type's model rejects.
        """
        return self.models[self.tag(data.get("type", self.default))].model_validate(data)


ROLE_TYPES: dict[str, RoleTypes] = {
    "controller": RoleTypes("controller", (TrackerConfig, TVLQRConfig), ControllerPluginConfig),
    "modulator": RoleTypes(
        "modulator", (WrenchSigmaDeltaConfig, SigmaDeltaConfig, PWPFConfig, PWMConfig),
        ModulatorPluginConfig,
    ),
    "observer": RoleTypes("observer", (KalmanConfig,), ObserverPluginConfig),
}
"""The sections whose keys depend on their ``type``."""


def _check_plugin_type(section: str, v: str) -> str:
    role = ROLE_TYPES[section]
    if role.tag(v) != PLUGIN_TAG:
        raise ValueError(f"{v!r} is a built-in type, with keys of its own (no params)")
    if _PLUGIN_SPEC.match(v.strip()):
        return v
    names = [repr(n) for n in role.names]
    choices = f"one of {', '.join(names)}," if len(names) > 1 else names[0]
    builtin = {n.lower(): n for m in role.builtin for n in role.names_of(m)}
    close = difflib.get_close_matches(v.strip().lower(), list(builtin), n=1, cutoff=0.6)
    hint = f" (did you mean {builtin[close[0]]!r}?)" if close else ""
    raise ValueError(f"must be {choices} or a plug-in {_PLUGIN_FORMS}{hint}")


def _section_tag(section: str) -> Any:
    def tag(value: Any) -> str | None:
        role = ROLE_TYPES[section]
        if isinstance(value, dict):
            return role.tag(value.get("type", role.default))
        if isinstance(value, Section):
            return role.tag(getattr(value, "type", None))
        return None  # not a mapping: the union's own error

    return Discriminator(
        tag, custom_error_type="section_type", custom_error_message="must be a mapping of keys"
    )


ControllerSection = Annotated[
    Annotated[TrackerConfig, Tag(TRACKER_TYPE)]
    | Annotated[TVLQRConfig, Tag(TVLQR_TYPE)]
    | Annotated[ControllerPluginConfig, Tag(PLUGIN_TAG)],
    _section_tag("controller"),
]
"""The ``controller:`` section: the model of its ``type``."""

ModulatorSection = Annotated[
    Annotated[WrenchSigmaDeltaConfig, Tag("wrench_sigma_delta")]
    | Annotated[SigmaDeltaConfig, Tag("sigma_delta")]
    | Annotated[PWPFConfig, Tag("pwpf")]
    | Annotated[PWMConfig, Tag("pwm")]
    | Annotated[ModulatorPluginConfig, Tag(PLUGIN_TAG)],
    _section_tag("modulator"),
]
"""The ``modulator:`` section: the model of its ``type``."""

ObserverSection = Annotated[
    Annotated[KalmanConfig, Tag(KALMAN_TYPE)] | Annotated[ObserverPluginConfig, Tag(PLUGIN_TAG)],
    _section_tag("observer"),
]
"""The ``observer:`` section: the model of its ``type``."""

_S = TypeVar("_S", bound=Section)


def builtin_settings(model: type[_S], cfg: Section | None) -> _S:
    """The settings a built-in implementation reads, from the section it is built with.

    ``cfg`` itself when it is a ``model``; the defaults when None; for a plug-in's section
    (a class of one's own derived from a built-in one, named by ``module:Class``) the
    section's shared keys and its ``params`` validated as ``model``.

    Raises
    ------
    TypeError : ``cfg`` is the section of another built-in implementation.
    pydantic.ValidationError : ``params`` that are not keys of ``model`` (a ValueError).
    """
    if cfg is None:
        return model()
    if isinstance(cfg, model):
        return cfg
    params = getattr(cfg, "params", None)
    if not isinstance(params, dict):
        raise TypeError(f"expected the settings {model.__name__}, got {type(cfg).__name__}")
    shared = {
        k: getattr(cfg, k)
        for k in type(cfg).model_fields
        if k in model.model_fields and k != "type"
    }
    return model.model_validate({**shared, **params})


def section_keys(section: str) -> list[str]:
    """Every key a config section can have (of a role's section: whatever its type)."""
    if section in ROLE_TYPES:
        return ROLE_TYPES[section].keys()
    model = Config.model_fields[section].annotation
    assert isinstance(model, type) and issubclass(model, BaseModel)
    return list(model.model_fields)


class ScenarioConfig(Section):
    """Scenario parameters (docs/design.md §5); each scenario reads the keys it needs."""

    initial_state: State7 = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), description="coast: the release state"
    )
    duration: Positive | None = Field(
        None, description="run length [s]; default: the scenario's planned duration"
    )
    segment_duration: Positive = Field(5.0, description="circle: time per segment [s]")
    radius: Positive = Field(0.5, description="circle: radius [m]")
    center: Vec2 = Field((0.5, 2.0), description="circle: centre [m]")
    states: Annotated[int, Field(strict=True, ge=3)] = Field(
        40, description="circle: states on the lap (semicircle: the first half of them)"
    )
    laps: Annotated[int, Field(strict=True, ge=1, le=100_000)] = Field(
        1, description="circle: laps (the one-lap plan repeated; for long runs)"
    )
    line_from: Vec2 = Field((0.0, 1.5), description="line: start at rest [m]")
    line_to: Vec2 = Field((2.0, 1.5), description="line: end at rest [m]")
    line_duration: Positive = Field(60.0, description="line: planned move [s]")
    hold: NonNegative = Field(20.0, description="line: hold at the end [s]")
    mission_file: str | None = Field(
        None, description="mission: the mission file (YAML: waypoints, hold), a path; "
        "flatfloor run mission FILE.yaml sets it")
    trajectory_file: str | None = Field(
        None, description="track: the plan to follow, a path: a flatfloor plan JSON or a CSV "
        "t,x,y,theta[,vx,vy,omega]; flatfloor run track --trajectory FILE sets it")


class Ros2Config(Section):
    """The nodes as ROS 2 nodes over rmw_zenoh (``sim.runtime.ros2``; ``--ros2``; see
    :mod:`flatfloor.runtime.ros2`)."""

    enabled: Annotated[bool, Field(strict=True)] = Field(
        False, description="speak rmw_zenoh's key layout, liveliness tokens and attachments, "
        "so ROS 2 nodes see and talk to flatfloor's (--ros2)"
    )
    domain_id: Annotated[int, Field(strict=True, ge=0, le=232)] | None = Field(
        None, description="ROS_DOMAIN_ID (null: $ROS_DOMAIN_ID, else 0; "
        "--domain-id)"
    )
    router: str = Field(
        "tcp/127.0.0.1:7447", description="the Zenoh router the nodes join (rmw_zenoh's "
        "router; if none listens on this loopback endpoint, flatfloor starts one; --router)"
    )
    distro: Literal["humble", "jazzy", "kilted", "rolling"] | None = Field(
        None, description="the ROS 2 distribution of the other nodes (null: $ROS_DISTRO, "
        "else jazzy); humble's rmw_zenoh has no type hashes"
    )


class RuntimeConfig(Section):
    """How the nodes run (``sim.runtime``; see :mod:`flatfloor.running.zenoh`)."""

    type: Literal["inproc", "zenoh"] = Field(
        "inproc",
        description="inproc: one process, lock-step; zenoh: one process per node over Zenoh "
        "on 127.0.0.1, lock-step driven by the simulator",
    )
    realtime: Annotated[bool, Field(strict=True)] = Field(
        False, description="zenoh: pace the ticks to the wall clock, count deadline misses"
    )
    step_timeout: Positive = Field(
        10.0, description="zenoh: a node that has not answered a tick in this long [s] ends "
        "the run"
    )
    startup_timeout: Positive = Field(
        120.0, description="zenoh: how long the node processes may take to come up [s]"
    )
    ros2: Ros2Config = Ros2Config()

    @model_validator(mode="after")
    def _realtime_needs_processes(self) -> RuntimeConfig:
        if self.realtime and self.type != "zenoh":
            raise ValueError("realtime needs type: zenoh (--runtime zenoh)")
        if self.ros2.enabled and self.type != "zenoh":
            raise ValueError("ros2 needs type: zenoh (--runtime zenoh --ros2)")
        return self


class SimConfig(Section):
    dt: Positive = Field(0.001, description="physics step [s]: 1 µs to 1 ms, a whole number "
                         "of nanoseconds")
    runtime: RuntimeConfig = RuntimeConfig()

    @field_validator("dt")
    @classmethod
    def _fine_enough(cls, v: float) -> float:
        if v > 0.001 + 1e-15:
            raise ValueError("must be 0.001 s (1 kHz) or finer")
        if v < 1e-6 - 1e-18:
            raise ValueError("must be 1e-06 s (1 MHz) or coarser")
        if abs(v * 1e9 - round(v * 1e9)) > 1e-6:
            raise ValueError("must be a whole number of nanoseconds")
        return v


class Config(Section):
    """A whole run's configuration."""

    seed: Annotated[int, Field(strict=True, ge=0)] = 0
    platform: PlatformConfig = PlatformConfig()
    plant: PlantConfig = PlantConfig()
    floor: FloorConfig = FloorConfig()
    sensors: SensorsConfig = SensorsConfig()
    controller: ControllerSection = TrackerConfig()
    planner: PlannerConfig = PlannerConfig()
    modulator: ModulatorSection = WrenchSigmaDeltaConfig()
    observer: ObserverSection = KalmanConfig()
    scenario: ScenarioConfig = ScenarioConfig()
    sim: SimConfig = SimConfig()


# ----------------------------------------------------------------------------- loading


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def read_config_file(path: Path) -> dict[str, Any]:
    """A config file's mapping, read safely (:mod:`flatfloor.yaml12`); {} if it is empty."""
    data = yaml12.load_file(path)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config file must be a mapping of sections")
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``a.b.c=value`` (value as YAML) into (["a", "b", "c"], value)."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. platform.mass=220")
    try:
        parsed = yaml12.loads(value, f"--set {key}") if value.strip() else None
    except ConfigError as e:
        raise ConfigError(f"--set {key}: the value {value!r} is not valid YAML ({e})") from None
    return key.split("."), parsed


def _retype(raw: dict[str, Any], section: str, type_name: Any) -> None:
    """Before ``raw[section]`` (a role's section) takes ``type: type_name``: drop the keys of
    its current type that the new type does not have (the settings of the implementation it
    replaces; a key that is neither type's is kept, to be reported)."""
    role = ROLE_TYPES[section]
    current = raw.get(section)
    if not isinstance(current, dict):
        return
    old = role.models[role.tag(current.get("type", role.default))]
    new = role.models[role.tag(type_name)]
    if old is not new:
        raw[section] = {
            k: v for k, v in current.items()
            if k not in old.model_fields or k in new.model_fields
        }


def merge_layer(raw: dict[str, Any], layer: dict[str, Any]) -> dict[str, Any]:
    """A config layer (a file's mapping) over the merged ``raw``, section by section and key
    by key. A layer that changes the ``type`` of a role's section first drops the keys of the
    previous type that the new one does not have, so that a later layer can change the
    implementation (``modulator: {type: pwpf}`` over a file written for ``pwm``)."""
    out = dict(raw)
    for section in ROLE_TYPES:
        new = layer.get(section)
        if isinstance(new, dict) and "type" in new:
            _retype(out, section, new["type"])
    return _merge(out, layer)


def apply_override(raw: dict[str, Any], path: list[str], value: Any) -> None:
    """Set the key ``path`` of ``raw`` to ``value`` (a ``--set``), creating sections on the
    way. Setting a role's ``type`` drops the keys of the previous type that the new one does
    not have, as :func:`merge_layer` does."""
    if len(path) == 2 and path[0] in ROLE_TYPES and path[1] == "type":
        _retype(raw, path[0], value)
    node = raw
    for part in path[:-1]:
        child = node.get(part)
        if child is None:
            child = {}
            node[part] = child
        if not isinstance(child, dict):
            raise ConfigError(f"--set {'.'.join(path)}: {part} is not a section")
        node = child
    node[path[-1]] = value


def _suggest(name: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(name, choices, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _split_tag(loc: tuple[Any, ...]) -> tuple[tuple[Any, ...], str | None]:
    """An error's location without the tag pydantic puts after a role's section (the
    model of its type), and that tag (None outside a role's section)."""
    if len(loc) >= 2 and loc[0] in ROLE_TYPES and loc[1] in ROLE_TYPES[loc[0]].models:
        return (loc[0], *loc[2:]), loc[1]
    return loc, None


def _model_for(loc: tuple[Any, ...], tag: str | None = None) -> type[BaseModel] | None:
    """The model holding the last key of ``loc`` (a location without tags; ``tag``: the
    model of a role's section, default its default type's)."""
    model: Any = Config
    for i, part in enumerate(loc[:-1]):
        if isinstance(part, int):
            continue
        if i == 0 and part in ROLE_TYPES:
            role = ROLE_TYPES[part]
            model = role.models.get(tag if tag is not None else role.default)
            if model is None:
                return None
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        ann = field.annotation
        # unwrap Optional[...] / list[...]
        for cand in (ann, *getattr(ann, "__args__", ())):
            inner = getattr(cand, "__args__", (cand,))
            for c in (cand, *inner):
                if isinstance(c, type) and issubclass(c, BaseModel):
                    model = c
                    break
            else:
                continue
            break
        else:
            return None
    return model if isinstance(model, type) else None


def _quoted(names: list[str]) -> str:
    shown = [f"plug-in types {_PLUGIN_FORMS}" if n == PLUGIN_TAG else repr(n) for n in names]
    return " and ".join(shown) if len(shown) < 3 else ", ".join(shown[:-1]) + " and " + shown[-1]


def _role_key_error(section: str, tag: str, key: str, raw: dict[str, Any] | None) -> str:
    """The message for a key that the model of a role's type does not have: whose key it
    is, or the closest key (of this type, else of another)."""
    role = ROLE_TYPES[section]
    given = ((raw or {}).get(section) or {}).get("type", role.default)
    type_name = given if isinstance(given, str) else tag
    owners = role.owners(key)
    if owners:
        return (
            f"{section}.{key}: not a key of {section} type {type_name!r} "
            f"(it belongs to {_quoted(owners)})"
        )
    hint = _suggest(key, list(role.models[tag].model_fields))
    if not hint:
        close = difflib.get_close_matches(key, role.keys(), n=1, cutoff=0.6)
        if close:
            hint = f" (did you mean {close[0]!r}? it belongs to {_quoted(role.owners(close[0]))})"
        elif tag == PLUGIN_TAG:
            hint = f" (a plug-in's own settings go under {section}.params)"
    return f"unknown key {section}.{key}{hint}"


def _format_error(err: ValidationError, source: str, raw: dict[str, Any] | None = None) -> str:
    """The first error of a validation, as one line naming the key (``raw``: the mapping
    validated, for the ``type`` a role's section names)."""
    e = err.errors()[0]
    loc, tag = _split_tag(tuple(e["loc"]))
    key = ".".join(str(p) for p in loc) or "(top level)"
    if e["type"] == "extra_forbidden":
        if tag is not None and len(loc) == 2:
            return f"{source}: {_role_key_error(str(loc[0]), tag, str(loc[1]), raw)}"
        model = _model_for(loc, tag)
        hint = _suggest(str(loc[-1]), list(model.model_fields)) if model else ""
        return f"{source}: unknown key {key}{hint}"
    msg = e["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    value = e.get("input")
    shown = "" if isinstance(value, dict) else f" (got {value!r})"
    return f"{source}: {key}: {msg}{shown}"


def build_config(raw: dict[str, Any], source: str = "config") -> Config:
    """Validate a raw mapping (already merged) into a :class:`Config`."""
    for k in raw:
        if k not in SECTIONS and k != "seed":
            raise ConfigError(
                f"{source}: unknown section {k}{_suggest(str(k), [*SECTIONS, 'seed'])}"
            )
    raw = dict(raw)
    platform_raw = raw.get("platform") or {}
    plant_raw = raw.get("plant") or {}
    if not isinstance(platform_raw, dict) or not isinstance(plant_raw, dict):
        bad = "platform" if not isinstance(platform_raw, dict) else "plant"
        raise ConfigError(f"{source}: {bad} must be a mapping of keys")
    # the plant defaults to the controller's platform, key by key
    raw["plant"] = {**platform_raw, **plant_raw}
    try:
        cfg = Config.model_validate(raw)
    except ValidationError as err:
        raise ConfigError(_format_error(err, source, raw)) from None
    _check_consistency(cfg, source)
    return cfg


def _largest_direction_gap(directions: list[tuple[float, float]]) -> float:
    """Largest angle [rad] between consecutive thrust directions around the circle. The
    thrusters can push the platform in every direction iff it is below π."""
    angles = sorted(math.atan2(d[1], d[0]) for d in directions)
    if not angles:
        return 2 * math.pi
    gaps = [b - a for a, b in zip(angles, angles[1:], strict=False)]
    gaps.append(angles[0] + 2 * math.pi - angles[-1])
    return max(gaps)


def _check_plant_fidelity(cfg: Config, source: str, n: int) -> None:
    """The centre of mass within the pads, and a gas supply the plant can carry."""
    p = cfg.plant
    if any(p.com_offset):
        loads = p.to_platform().pad_loads(1.0)
        if loads.min() <= 0.0:
            raise ConfigError(
                f"{source}: plant.com_offset: ({p.com_offset[0]}, {p.com_offset[1]}) m is "
                f"outside the pads' triangle (pad_radius {p.pad_radius} m): the platform "
                "would tip")
    g = p.gas
    fill = g.fill_pressure * g.volume / (g.gas_constant * g.fill_temperature)
    if g.empty_pressure >= g.fill_pressure:
        raise ConfigError(f"{source}: plant.gas.empty_pressure: must be below fill_pressure")
    if g.empty_pressure > g.regulator_pressure:
        raise ConfigError(
            f"{source}: plant.gas.empty_pressure: must not be above regulator_pressure")
    if g.enabled and g.droop * (n - 1) >= 1.0:
        raise ConfigError(
            f"{source}: plant.gas.droop: {g.droop} per valve leaves no pressure with all "
            f"{n} valves open (droop × (n − 1) must be below 1)")
    if g.enabled and fill >= p.mass:
        raise ConfigError(
            f"{source}: plant.gas: the filled tank's {fill:.3g} kg of gas is not less than "
            f"plant.mass ({p.mass} kg)")
    if g.enabled and fill * g.gyration_radius**2 >= p.inertia:
        raise ConfigError(
            f"{source}: plant.gas.gyration_radius: the gas's inertia "
            f"({fill * g.gyration_radius**2:.3g} kg m^2) is not less than plant.inertia")


def _check_consistency(cfg: Config, source: str) -> None:
    if cfg.floor.map not in ("flat", "default"):
        check_path(cfg.floor.map, f"{source}: floor.map")
    for section in ("platform", "plant"):
        dirs = [d for _, d, _ in getattr(cfg, section).thruster_specs()]
        gap = _largest_direction_gap(dirs)
        if gap >= math.pi - 1e-9:
            raise ConfigError(
                f"{source}: {section}.thrusters: the thrusters cannot push the platform in "
                f"every direction (their directions leave a {math.degrees(gap):.0f}° gap; "
                "they must not all lie in one half-plane)"
            )
    n = len(cfg.plant.thruster_specs())
    for key in ("thruster_force_scale", "thruster_angle_error_deg", "thruster_position_error"):
        value = getattr(cfg.plant, key)
        if value is not None and len(value) != n:
            raise ConfigError(
                f"{source}: plant.{key}: expected {n} values (one per thruster), got {len(value)}"
            )
    for key in ("failed_thrusters", "stuck_open_thrusters"):
        for i in getattr(cfg.plant, key):
            if not 0 <= i < n:
                raise ConfigError(f"{source}: plant.{key}: no thruster {i} (have 0…{n - 1})")
    for k, f in enumerate(cfg.plant.fault_schedule):
        if not 0 <= f.thruster < n:
            raise ConfigError(
                f"{source}: plant.fault_schedule.{k}.thruster: no thruster {f.thruster} "
                f"(have 0…{n - 1})"
            )
    for k, sf in enumerate(cfg.sensors.fault_schedule):
        if sf.end is not None and sf.end < sf.start:
            raise ConfigError(f"{source}: sensors.fault_schedule.{k}: end is before start")
        if sf.fault == "latency" and sf.magnitude < 0:
            raise ConfigError(f"{source}: sensors.fault_schedule.{k}.magnitude: negative latency")
    _check_plant_fidelity(cfg, source, n)
    if cfg.platform.thrusters is not None and len(cfg.platform.thruster_specs()) != n:
        raise ConfigError(f"{source}: plant and platform must list the same number of thrusters")


def load_config(
    files: list[str | Path] | None = None,
    overrides: list[str] | None = None,
    base: dict[str, Any] | None = None,
) -> Config:
    """Load the configuration.

    Parameters
    ----------
    files : YAML files applied in order over the embedded defaults.
    overrides : ``KEY=VALUE`` strings (value parsed as YAML) applied last.
    base : a raw mapping applied before the files (e.g. a scenario's own defaults).

    Raises
    ------
    ConfigError : one line naming the file or ``--set`` and the key at fault.
    """
    raw: dict[str, Any] = dict(base or {})
    source = "config"
    for f in files or []:
        path = Path(f)
        raw = merge_layer(raw, read_config_file(path))
        source = str(path)
    for text in overrides or []:
        keys, value = parse_override(text)
        apply_override(raw, keys, value)
    if overrides:
        source = "--set" if not files else f"{source} / --set"
    return build_config(raw, source)


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The configuration as plain data (for logs and reports)."""
    return cfg.model_dump(mode="json")
