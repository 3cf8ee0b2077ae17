"""Configuration: YAML files and ``--set`` overrides loaded into typed, validated models.

Sections: ``platform, plant, floor, sensors, controller, planner, modulator, observer,
scenario, sim`` and a top-level ``seed``. Values are SI units and radians, except keys ending
in ``_deg``. Unknown keys and wrong types are errors that name the key.

``plant`` has the keys of ``platform`` (plus model-error keys of its own) and defaults to it:
the truth plant is the controller's platform unless something is overridden.

Loading order: embedded defaults ← each ``--config`` file in turn ← each ``--set`` in turn.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from flatfloor.errors import ConfigError
from flatfloor.model.platform import ESA_LAYOUT, Platform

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
        position errors are applied to the geometry.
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
        return Platform(
            mass=self.mass, inertia=self.inertia, wheel_inertia=self.wheel_inertia,
            radius=self.radius, positions=pos, directions=dirs, forces=forces,
            wheel_torque_limit=self.wheel_torque_limit,
            wheel_speed_limit=self.wheel_speed_limit, pad_radius=self.pad_radius,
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


class PlantConfig(PlatformConfig):
    """The truth plant: the platform's keys (defaulting to ``platform``) plus model errors."""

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


class FloorConfig(Section):
    """The floor: a Gazebo-style height map, or perfectly flat."""

    map: str = Field("flat", description="'flat', 'default' or a path to a PNG height map")
    size: Positive | Vec2 = Field(9.0, description="side of the map [m], or (x, y) sides")
    height_range: NonNegative = Field(
        0.0008, description="height of a white pixel above a black one [m]"
    )
    area: Vec2 = Field((4.8, 9.0), description="usable floor (x, y) extent, centred [m]")
    contact: Literal["pads", "single"] = "pads"

    @field_validator("area")
    @classmethod
    def _positive_area(cls, v: Vec2) -> Vec2:
        if min(v) <= 0:
            raise ValueError("both sides must be positive")
        return v


class SensorsConfig(Section):
    """Motion capture and wheel encoder."""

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


class ControllerConfig(Section):
    type: str = Field(
        "flatfloor.control.tvlqr:TVLQR",
        description="implementation: 'package.module:Class' or 'path/file.py:Class'",
    )
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="settings of a plug-in implementation (see flatfloor.control.roles); "
        "the implementation validates them",
    )
    rate: Positive = Field(10.0, description="controller rate [Hz]")
    q: list[NonNegative] | None = Field(None, description="diagonal of Q; default Bryson")
    r: list[NonNegative] | None = Field(None, description="diagonal of R; default Bryson")
    qf: list[NonNegative] | None = Field(
        None, description="diagonal of Q_f; default: the hold controller's cost-to-go"
    )
    # Bryson's rule (used where q / r are not given): Q_ii = 1 / max_error_i², R_jj = 1 /
    # max_input_j². See flatfloor.control.tvlqr for why these values.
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


class PlannerConfig(Section):
    knots: Annotated[int, Field(strict=True, ge=3)] = 41
    r: list[NonNegative] | None = Field(None, description="diagonal of R; default identity")
    max_speed: Positive = Field(1.0, description="[m/s]")
    max_angular_rate_deg: Positive = Field(30.0, description="[deg/s]")
    tolerance: Positive = 1e-10
    max_iterations: Annotated[int, Field(strict=True, ge=1)] = 500


class ModulatorConfig(Section):
    type: str = Field(
        "sigma_delta",
        description="sigma_delta | pwpf | pwm | 'package.module:Class' | 'path/file.py:Class'",
    )
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="settings of a plug-in implementation (see flatfloor.control.roles); "
        "the implementation validates them",
    )
    min_on: NonNegative = 0.1
    min_off: NonNegative = 0.2
    # PWPF (type "pwpf"): first-order filter K_m/(τ_m s + 1) on the normalised error
    # (request/f̄ − valve), Schmitt trigger on at pwpf_on, off at pwpf_off
    pwpf_gain: Positive = Field(16.0, description="PWPF filter gain K_m")
    pwpf_time_constant: Positive = Field(1.0, description="PWPF filter time constant τ_m [s]")
    pwpf_on: Positive = Field(0.5, description="PWPF Schmitt trigger on threshold")
    pwpf_off: NonNegative = Field(0.1, description="PWPF Schmitt trigger off threshold")
    # PWM (type "pwm"): duty cycle request/f̄ over a fixed window, on first then off
    pwm_window: Positive = Field(1.0, description="PWM window [s]")


class ObserverConfig(Section):
    """The state observer. The process-noise keys are one-sigma values of disturbances held
    constant over each controller period (see :mod:`flatfloor.control.observer`)."""

    type: str = Field(
        "flatfloor.control.observer:KalmanFilter",
        description="implementation: 'package.module:Class' or 'path/file.py:Class'",
    )
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="settings of a plug-in implementation (see flatfloor.control.roles); "
        "the implementation validates them",
    )
    accel_noise: NonNegative = Field(
        0.01, description="unmodelled world-frame acceleration, e.g. floor slope [m/s^2]"
    )
    angular_accel_noise: NonNegative = Field(
        0.001, description="unmodelled angular acceleration of the body [rad/s^2]"
    )
    thruster_force_error: NonNegative = Field(
        0.05, description="force error of an open thruster, relative to its commanded force"
    )
    wheel_torque_noise: NonNegative = Field(
        0.005, description="wheel torque error: friction, motor constant [N m]"
    )
    gate_probability: Annotated[float, Field(strict=True, gt=0, lt=1)] = Field(
        1e-6, description="chance that the chi-square gate rejects a good measurement"
    )
    soft_gate: Annotated[float, Field(strict=True, ge=1)] = Field(
        10.0,
        description="a measurement beyond the gate but within soft_gate × the gate is fused "
        "with the prediction's covariance inflated to match it (model mismatch, e.g. a failed "
        "thruster); beyond, it is rejected (outlier). 1: reject everything beyond the gate",
    )
    history: Positive = Field(
        1.0, description="oldest measurement age (latency) that can still be fused [s]"
    )
    max_rejections: Annotated[int, Field(strict=True, ge=0)] = Field(
        10,
        description="re-initialise from the measurements after this many consecutive "
        "finite ones are gated out (0: never)",
    )


class ScenarioConfig(Section):
    """Scenario parameters (DESIGN §5); each scenario reads the keys it needs."""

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
    laps: Annotated[int, Field(strict=True, ge=1)] = Field(
        1, description="circle: laps (the one-lap plan repeated; for long runs)"
    )
    line_from: Vec2 = Field((0.0, 1.5), description="line: start at rest [m]")
    line_to: Vec2 = Field((2.0, 1.5), description="line: end at rest [m]")
    line_duration: Positive = Field(60.0, description="line: planned move [s]")
    hold: NonNegative = Field(20.0, description="line: hold at the end [s]")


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

    @model_validator(mode="after")
    def _realtime_needs_processes(self) -> RuntimeConfig:
        if self.realtime and self.type != "zenoh":
            raise ValueError("realtime needs type: zenoh (--runtime zenoh)")
        return self


class SimConfig(Section):
    dt: Positive = Field(0.001, description="physics step [s]")
    runtime: RuntimeConfig = RuntimeConfig()

    @field_validator("dt")
    @classmethod
    def _fine_enough(cls, v: float) -> float:
        if v > 0.001 + 1e-15:
            raise ValueError("must be 0.001 s (1 kHz) or finer")
        return v


class Config(Section):
    """A whole run's configuration."""

    seed: Annotated[int, Field(strict=True, ge=0)] = 0
    platform: PlatformConfig = PlatformConfig()
    plant: PlantConfig = PlantConfig()
    floor: FloorConfig = FloorConfig()
    sensors: SensorsConfig = SensorsConfig()
    controller: ControllerConfig = ControllerConfig()
    planner: PlannerConfig = PlannerConfig()
    modulator: ModulatorConfig = ModulatorConfig()
    observer: ObserverConfig = ObserverConfig()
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


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config ({e.strerror or e})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}{where}: {problem}") from None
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
        parsed = yaml.safe_load(value) if value.strip() else None
    except yaml.YAMLError:
        raise ConfigError(f"--set {key}: the value {value!r} is not valid YAML") from None
    return key.split("."), parsed


def _apply_override(raw: dict[str, Any], path: list[str], value: Any) -> None:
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


def _model_for(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    model: Any = Config
    for part in loc[:-1]:
        if isinstance(part, int):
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


def _format_error(err: ValidationError, source: str) -> str:
    e = err.errors()[0]
    loc = tuple(e["loc"])
    key = ".".join(str(p) for p in loc) or "(top level)"
    if e["type"] == "extra_forbidden":
        model = _model_for(loc)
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
        raise ConfigError(_format_error(err, source)) from None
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


def _check_consistency(cfg: Config, source: str) -> None:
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
        raw = _merge(raw, _read_yaml(path))
        source = str(path)
    for text in overrides or []:
        keys, value = parse_override(text)
        _apply_override(raw, keys, value)
        if overrides:
            source = "--set" if not files else f"{source} / --set"
    return build_config(raw, source)


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The configuration as plain data (for logs and reports)."""
    return cfg.model_dump(mode="json")
