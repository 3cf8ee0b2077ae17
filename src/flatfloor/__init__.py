"""flatfloor: simulation and control of air-bearing platforms on flat-floor testbeds.

The data flow is plant → sensors → observer → controller → modulator → plant, with the
planner feeding the controller. The packages, lowest layer first (docs/architecture.md):

- :mod:`flatfloor.model`     platform description and the one definition of the dynamics
- :mod:`flatfloor.messages`  the messages, their topics and ROS 2 types
- :mod:`flatfloor.config`    the configuration schema
- :mod:`flatfloor.runtime`   nodes, the lock-step executor, the Zenoh transport
- :mod:`flatfloor.sim`       the truth: plant kernel, actuators, floor map, sensors
- :mod:`flatfloor.control`   planner, controllers, modulators, observers
- :mod:`flatfloor.analysis`  the recorder, metrics and figures
- :mod:`flatfloor.io`        logs, CSV, the report, the live view
- :mod:`flatfloor.scenarios` the scenario registry
- :mod:`flatfloor.running`   one run description, executed in one process or over Zenoh
- :mod:`flatfloor.api`       this module's functions: :func:`load_config`, :func:`run`,
  :func:`plan`

``import flatfloor`` is light: the API's modules load on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from flatfloor._version import __version__

if TYPE_CHECKING:
    from flatfloor.api import Run, load_config, plan, run, scenarios

__all__ = ["Run", "__version__", "load_config", "plan", "run", "scenarios"]
_API = frozenset({"Run", "load_config", "plan", "run", "scenarios"})


def __getattr__(name: str) -> Any:
    if name in _API:
        # the API pulls in numpy, CasADi and numba: loaded on first use, so that the command
        # line's --help (which imports this package) stays fast
        from flatfloor import api

        return getattr(api, name)
    raise AttributeError(f"module 'flatfloor' has no attribute {name!r}")
