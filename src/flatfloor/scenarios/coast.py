"""``coast``: no control; the platform is released at ``scenario.initial_state`` for
``scenario.duration`` seconds (default 60 s).

Its reference is the motion a flat, frictionless floor would give (uniform straight-line
motion and constant turn rate), so its errors measure what the floor does to the platform.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from flatfloor.config import Config
from flatfloor.scenarios.base import FreeScenario, ReferenceFn


def ballistic_reference(x0: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Free motion on a flat floor from x0, shape (7,), at times t, shape (k,) [s]:
    states, shape (k, 7)."""
    ref = np.tile(np.asarray(x0, dtype=float), (len(t), 1))
    ref[:, 0:3] += np.outer(t, x0[3:6])
    return ref


class Coast(FreeScenario):
    name = "coast"
    summary = "released with no control for 60 s: what the floor does to the platform"

    def reference(self, cfg: Config) -> ReferenceFn:
        x0 = np.array(cfg.scenario.initial_state, dtype=float)
        return lambda t: ballistic_reference(x0, t)


SCENARIO = Coast()
