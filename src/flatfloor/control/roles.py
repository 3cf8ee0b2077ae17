"""Replaceable modules: the implementation of each role, named in the config.

The config names the class that plays each role of the tracker (docs/design.md §3)::

    controller:
      type: flatfloor.control.tvlqr:TVLQR        # the default
    observer:
      type: mypkg.estimation:MyObserver          # an importable module …
    modulator:
      type: examples/my_modulator.py:MyModulator # … or a Python file (relative to the cwd)

A name is ``module:Class`` (``module`` importable, the current directory on the path as with
``python -m``) or ``path/to/file.py:Class``. The modulator also takes the built-in names
``sigma_delta``, ``pwpf`` and ``pwm``. The keys of a role's section are those of its type
(:data:`flatfloor.config.ROLE_TYPES`): a built-in implementation's own keys (e.g.
``controller.q``, ``modulator.pwpf_gain``), or for a plug-in the keys every type of the role
shares (``controller.rate``, ``modulator.min_on`` / ``min_off``) and ``params:``, a free
mapping the implementation validates itself (see ``examples/``). A class of one's own
derived from a built-in one gets a plug-in's section; the built-in reads its keys from
``params`` (:func:`flatfloor.config.builtin_settings`).

The roles
---------
An implementation need not subclass anything: it fits its role when it has the role's
methods (the :class:`Controller`, :class:`Observer` and :class:`Modulator` protocols) and can
be built from the role's arguments. It is built by its classmethod ``from_config(...)`` when
it has one, else by calling the class with the same arguments:

- controller, built from ``(trajectory, platform, cfg, period_s)`` once per planned
  trajectory: ``step(t, x_hat) -> u``;
- observer, built from ``(platform, period_s, sensors_cfg, cfg)``: ``reset(x0, P0, t0)``,
  ``step(t, y, y_time, u_sent) -> x_hat``, attributes ``x`` and ``P``;
- modulator, built from ``(forces, period_s, cfg)``: ``reset()``,
  ``step(t, f_request) -> bool[n]``.

``cfg`` is the role's config section, the model of its type
(:data:`~flatfloor.config.ControllerSection`, :data:`~flatfloor.config.ObserverSection`,
:data:`~flatfloor.config.ModulatorSection`; a plug-in's is
:class:`~flatfloor.config.ControllerPluginConfig`,
:class:`~flatfloor.config.ObserverPluginConfig` or
:class:`~flatfloor.config.ModulatorPluginConfig`), ``platform`` the controller's
:class:`~flatfloor.model.platform.Platform`, ``period_s`` the controller period [s],
``trajectory`` a :class:`~flatfloor.control.trajectory.Trajectory`, ``forces`` the thrust of
each thruster, shape (n,) [N]. The built-in
:class:`~flatfloor.control.tvlqr.TVLQR` is designed by :func:`flatfloor.control.tvlqr.tvlqr`.

A wrong name, a class without the role's methods, or one that cannot be built from the role's
arguments is a :class:`~flatfloor.errors.ConfigError` naming the key, e.g.
``controller.type: no module named 'mypkg'`` or
``controller.type: MyCtrl has no step(t, x_hat)``. A ``ValueError`` or ``TypeError`` raised
while building the implementation becomes a one-line ``ConfigError`` naming the role too.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor.control.modulators import MODULATORS, builtin_modulator
from flatfloor.control.tvlqr import TVLQR, tvlqr
from flatfloor.errors import ConfigError

if TYPE_CHECKING:
    from flatfloor.config import (
        Config,
        ControllerBase,
        ModulatorBase,
        ObserverBase,
        SensorsConfig,
    )
    from flatfloor.control.trajectory import Trajectory
    from flatfloor.model.platform import Platform

Array = NDArray[np.float64]

# ----------------------------------------------------------------------------- protocols


@runtime_checkable
class Controller(Protocol):
    """Feedback about a planned trajectory (one instance per trajectory)."""

    def step(self, t: float, x_hat: ArrayLike) -> ArrayLike:
        """The relaxed-model control to hold over [t, t + h): shape (1 + n,),
        [τ, f_0 … f_{n-1}] in [N m, N …], given the estimate ``x_hat``, shape (7,)."""
        ...


@runtime_checkable
class Observer(Protocol):
    """State estimation from measurements and the commands actually sent."""

    @property
    def x(self) -> ArrayLike:
        """Current estimate, shape (7,) [m, m, rad, m/s, m/s, rad/s, rad/s]."""
        ...

    @property
    def P(self) -> ArrayLike:
        """Covariance of the current estimate, shape (7, 7)."""
        ...

    def reset(self, x0: ArrayLike, P0: ArrayLike | None = None, t0: float = 0.0) -> None:
        """Start over from ``x0`` (shape (7,)) with covariance ``P0`` (None: the
        implementation's default) at time ``t0`` [s]."""
        ...

    def step(
        self, t: float, y: ArrayLike | None, y_time: float | None, u_sent: ArrayLike
    ) -> ArrayLike:
        """Advance to ``t`` [s] and fuse ``y`` (shape (7,), taken at ``y_time`` [s]; None:
        prediction only) given the command ``u_sent`` (shape (1 + n,)) held since the
        previous call; return the estimate, shape (7,)."""
        ...


@runtime_checkable
class Modulator(Protocol):
    """Continuous thruster force requests → on/off valve commands held for one period."""

    def reset(self) -> None:
        """All valves closed; state cleared."""
        ...

    def step(self, t: float, f_request: ArrayLike) -> ArrayLike:
        """Valve commands for [t, t + h): bool, shape (n,), given the force each thruster
        should give, shape (n,) [N]."""
        ...


# ----------------------------------------------------------------------------- roles


@dataclass(frozen=True)
class Role:
    """What an implementation of a role must provide.

    Attributes
    ----------
    name : the role and its config section ("controller", "observer", "modulator")
    build_args : the arguments it is built from, in order
    methods : method name → the parameters it must accept (after ``self``)
    attributes : attributes an instance must have
    """

    name: str
    build_args: tuple[str, ...]
    methods: dict[str, tuple[str, ...]]
    attributes: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return f"{self.name}.type"


ROLES: dict[str, Role] = {
    "controller": Role(
        "controller", ("trajectory", "platform", "cfg", "period_s"), {"step": ("t", "x_hat")}
    ),
    "observer": Role(
        "observer",
        ("platform", "period_s", "sensors_cfg", "cfg"),
        {"reset": ("x0", "P0", "t0"), "step": ("t", "y", "y_time", "u_sent")},
        ("x", "P"),
    ),
    "modulator": Role(
        "modulator", ("forces", "period_s", "cfg"), {"reset": (), "step": ("t", "f_request")}
    ),
}
"""The replaceable roles of the tracker."""

_NAME = re.compile(r"^(?P<where>[^:]+):(?P<cls>[A-Za-z_][A-Za-z0-9_]*)$")


def _builtin_modulators() -> dict[str, type]:
    return dict(MODULATORS)


def _builtin_modulator(type_name: str) -> type | None:
    return builtin_modulator(type_name)


def _load_file(path: Path, key: str) -> Any:
    if not path.is_file():
        raise ConfigError(f"{key}: no such file {str(path)!r}")
    name = "flatfloor_plugin_" + re.sub(r"\W", "_", str(path.resolve().with_suffix("")))
    module = sys.modules.get(name)
    if module is not None:
        return module
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"{key}: cannot import {str(path)!r}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except SystemExit as e:
        del sys.modules[name]
        raise ConfigError(f"{key}: importing {path} called sys.exit({e.code!r})") from None
    except Exception as e:
        del sys.modules[name]
        raise ConfigError(f"{key}: importing {path} failed: {type(e).__name__}: {e}") from None
    return module


def _load_module(module_name: str, key: str) -> Any:
    added = False
    cwd = str(Path.cwd())
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)  # as `python -m` would: modules next to where the user runs
        added = True
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        missing = e.name or module_name
        raise ConfigError(f"{key}: no module named {missing!r}") from None
    except SystemExit as e:
        raise ConfigError(f"{key}: importing {module_name} called sys.exit({e.code!r})") from None
    except Exception as e:
        raise ConfigError(
            f"{key}: importing {module_name} failed: {type(e).__name__}: {e}"
        ) from None
    finally:
        if added and cwd in sys.path:
            sys.path.remove(cwd)


def _params(fn: Callable[..., Any]) -> list[inspect.Parameter] | None:
    try:
        return list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):  # builtins without a signature: trust them
        return None


def _accepts(fn: Callable[..., Any], n_args: int) -> bool:
    """Whether ``fn`` (bound or unbound without self) can be called with ``n_args``
    positional arguments."""
    params = _params(fn)
    if params is None:
        return True
    try:
        inspect.Signature(params).bind(*range(n_args))
    except TypeError:
        return False
    return True


def _signature(names: tuple[str, ...]) -> str:
    return f"({', '.join(names)})"


def check_role_class(role: Role, cls: type) -> None:
    """Check that ``cls`` has the role's methods and a way to be built from the role's
    arguments; raise :class:`ConfigError` naming ``role.key`` if not."""
    key, name = role.key, cls.__name__
    for method, args in role.methods.items():
        fn = inspect.getattr_static(cls, method, None)
        if fn is None or not callable(getattr(cls, method, None)):
            raise ConfigError(f"{key}: {name} has no {method}{_signature(args)}")
        bound = getattr(cls, method)
        # an instance method: self plus the arguments
        n = len(args) + (0 if isinstance(fn, staticmethod | classmethod) else 1)
        if not _accepts(bound, n):
            raise ConfigError(
                f"{key}: {name}.{method} does not take {_signature(args)}"
            )
    if _builder(role, cls) is None:
        raise ConfigError(
            f"{key}: {name} cannot be built from {_signature(role.build_args)}: give it a "
            f"classmethod from_config{_signature(role.build_args)} or that constructor"
        )


def _builder(role: Role, cls: type) -> Callable[..., Any] | None:
    """The callable that builds an instance of ``cls`` from the role's arguments."""
    special = _special_builders().get(cls)
    if special is not None:
        return special
    n = len(role.build_args)
    factory = getattr(cls, "from_config", None)
    if callable(factory):
        return factory if _accepts(factory, n) else None
    init = cls.__init__  # type: ignore[misc]
    if init is object.__init__:
        return None
    return cls if _accepts(cls, n) else None


def _special_builders() -> dict[type, Callable[..., Any]]:
    """Built-in classes that are designed by a function rather than constructed."""
    return {TVLQR: tvlqr}


def resolve(role_name: str, type_name: str) -> type:
    """The class named ``type_name`` for the role ``role_name``, checked against the role.

    Parameters
    ----------
    role_name : "controller", "observer" or "modulator"
    type_name : ``module:Class``, ``path/file.py:Class`` or (modulator) a built-in name

    Raises
    ------
    ConfigError : one line naming ``<role>.type`` and what is wrong.
    """
    role = ROLES[role_name]
    key = role.key
    if role_name == "modulator":
        builtin = _builtin_modulator(type_name)
        if builtin is not None:
            return builtin
    m = _NAME.match(type_name.strip())
    if m is None:
        hint = (
            "one of " + ", ".join(_builtin_modulators()) + ", or "
            if role_name == "modulator"
            else ""
        )
        raise ConfigError(
            f"{key}: {type_name!r} is not {hint}'package.module:Class' or 'path/file.py:Class'"
        )
    where, cls_name = m.group("where"), m.group("cls")
    if where.endswith(".py") or "/" in where or "\\" in where:
        module = _load_file(Path(where), key)
    else:
        module = _load_module(where, key)
    found = getattr(module, cls_name, None)
    if found is None:
        raise ConfigError(f"{key}: {where} has no class {cls_name!r}")
    if not isinstance(found, type):
        raise ConfigError(f"{key}: {where}:{cls_name} is not a class")
    check_role_class(role, found)
    return found


def _one_line(e: Exception) -> str:
    """An exception as one line; a pydantic validation error as ``key: what``."""
    errors = getattr(e, "errors", None)
    if callable(errors):
        try:
            first = errors()[0]
            loc = ".".join(str(p) for p in first["loc"])
            return f"{loc}: {first['msg']}" if loc else str(first["msg"])
        except (TypeError, KeyError, IndexError):
            pass
    return f"{type(e).__name__}: {e}"


def _build(role_name: str, cls: type, *args: Any) -> Any:
    role = ROLES[role_name]
    builder = _builder(role, cls)
    if builder is None:  # pragma: no cover - resolve() checked it
        check_role_class(role, cls)
    assert builder is not None
    try:
        obj = builder(*args)
    except (ValueError, TypeError) as e:
        raise ConfigError(
            f"{role_name}: {cls.__name__} could not be built: {_one_line(e)}"
        ) from None
    for attr in role.attributes:
        if not hasattr(obj, attr):
            raise ConfigError(f"{role.key}: {cls.__name__} has no attribute {attr!r}")
    return obj


# ----------------------------------------------------------------------------- a run's roles


class RoleClasses:
    """The implementation of each role for one run, resolved from the config when first
    needed (:func:`resolve_roles` resolves them all at once, to check a config up front).

    Parameters
    ----------
    cfg : the run's configuration (``controller.type``, ``observer.type``, ``modulator.type``)
    """

    def __init__(self, cfg: Config) -> None:
        self._types = {
            "controller": cfg.controller.type,
            "observer": cfg.observer.type,
            "modulator": cfg.modulator.type,
        }
        self._classes: dict[str, type] = {}

    def cls(self, role: str) -> type:
        """The class that plays ``role`` (resolved and checked on first use)."""
        if role not in self._classes:
            self._classes[role] = resolve(role, self._types[role])
        return self._classes[role]

    @property
    def controller(self) -> type:
        return self.cls("controller")

    @property
    def observer(self) -> type:
        return self.cls("observer")

    @property
    def modulator(self) -> type:
        return self.cls("modulator")

    def make_controller(
        self, trajectory: Trajectory, platform: Platform, cfg: ControllerBase, period_s: float
    ) -> Controller:
        """Build the controller for a trajectory."""
        return _build("controller", self.controller, trajectory, platform, cfg, period_s)  # type: ignore[no-any-return]

    def make_observer(
        self,
        platform: Platform,
        period_s: float,
        sensors_cfg: SensorsConfig,
        cfg: ObserverBase,
    ) -> Observer:
        """Build the observer."""
        return _build("observer", self.observer, platform, period_s, sensors_cfg, cfg)  # type: ignore[no-any-return]

    def make_modulator(
        self, forces: ArrayLike, period_s: float, cfg: ModulatorBase
    ) -> Modulator:
        """Build the modulator."""
        return _build("modulator", self.modulator, forces, period_s, cfg)  # type: ignore[no-any-return]


def resolve_roles(cfg: Config, check: bool = True) -> RoleClasses:
    """The run's role implementations; with ``check``, resolve and check
    ``controller.type``, ``observer.type`` and ``modulator.type`` now (a one-line
    :class:`ConfigError` if one does not fit), else each when first used."""
    roles = RoleClasses(cfg)
    if check:
        for role in ROLES:
            roles.cls(role)
    return roles
