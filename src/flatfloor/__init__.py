"""flatfloor: simulation and control of air-bearing platforms on flat-floor testbeds.

The data flow is plant → sensors → observer → controller → modulator → plant, with the
planner feeding the controller:

- :mod:`flatfloor.model`   platform description and the one definition of the dynamics
- :mod:`flatfloor.sim`     the truth: plant kernel, actuators, floor map, sensors
- :mod:`flatfloor.control` planner, controllers, modulators, observers
- :mod:`flatfloor.runtime` messages, nodes and the lock-step executor
- :mod:`flatfloor.analysis` metrics and figures
- :mod:`flatfloor.io`      configuration and output files
"""

__version__ = "0.1.0"
