"""The Python API: configure, run and plan, as the command line does.

>>> import flatfloor
>>> r = flatfloor.run("line", overrides=["scenario.hold=0"])      # doctest: +SKIP
>>> r.metrics["e_xy_m"]                                           # doctest: +SKIP
>>> r.save("out/line")            # what `flatfloor run line --out out/line` writes

Every function takes the same configuration as the command line: YAML files and ``KEY=VALUE``
overrides over the embedded defaults (see :func:`load_config`).
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flatfloor import config as _config
from flatfloor.config import Config
from flatfloor.control.planner import Planner, PlanResult
from flatfloor.io.folder import OutputFolder
from flatfloor.io.outputs import timeseries_columns
from flatfloor.running.description import describe
from flatfloor.running.record import DATA_FILES, RecordedRun, record, write_views
from flatfloor.scenarios import registry

if TYPE_CHECKING:
    import pandas

__all__ = ["Run", "load_config", "plan", "run", "scenarios"]


def load_config(files: Sequence[str | Path] = (), overrides: Sequence[str] = ()) -> Config:
    """The configuration of YAML ``files`` (applied in order) and ``KEY=VALUE``
    ``overrides`` (values parsed as YAML) over the embedded defaults, as ``--config`` and
    ``--set`` give it.

    Raises
    ------
    flatfloor.errors.ConfigError : one line naming the file or override and the key at fault
    """
    return _config.load_config(list(files), list(overrides))


def scenarios() -> tuple[str, ...]:
    """The names of the registered scenarios (``flatfloor run`` takes the same)."""
    return registry.names()


class Run:
    """A finished run (from :func:`run`).

    Attributes
    ----------
    scenario : str — the scenario's name
    config : Config — the run's configuration
    metrics : dict — the metrics, as ``metrics.json`` has them (errors [m, deg], impulse
        [N s], times [s])
    events : list of dict — faults and saturation, as ``events.json`` has them
    """

    def __init__(self, recorded: RecordedRun, folder: tempfile.TemporaryDirectory[str]
                 ) -> None:
        self._recorded = recorded
        self._folder = folder
        self._cleanup = weakref.finalize(self, folder.cleanup)
        self._timeseries: dict[str, NDArray[np.float64]] | None = None
        self.scenario = recorded.desc.name
        self.config = recorded.desc.cfg
        self.metrics: dict[str, Any] = dict(recorded.outcome.metrics)
        self.events: list[dict[str, Any]] = recorded.events

    @property
    def timeseries(self) -> dict[str, NDArray[np.float64]]:
        """Every recorded sample, one array per column of ``timeseries.csv``, each shape
        (n_samples,): ``t`` [s], the truth ``x, y, theta, vx, vy, omega, wheel_speed``,
        ``ref_*``, ``est_*``, ``meas_*``, the commands ``tau`` [N m] and ``f0 …`` (0/1)."""
        if self._timeseries is None:
            path = Path(self._folder.name) / "timeseries.csv"
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            names = timeseries_columns(self._recorded.desc.model.n_thrusters)
            self._timeseries = {n: data[:, i].copy() for i, n in enumerate(names)}
        return self._timeseries

    def to_dataframe(self) -> pandas.DataFrame:
        """:attr:`timeseries` as a pandas DataFrame, one row per sample (needs pandas)."""
        try:
            import pandas as pd  # the optional 'pandas' extra
        except ImportError:
            raise ImportError("Run.to_dataframe needs pandas: pip install 'flatfloor[pandas]'"
                              ) from None
        return pd.DataFrame(self.timeseries)

    def save(self, directory: str | Path, overwrite: bool = False, figures: bool = False
             ) -> Path:
        """Write the files ``flatfloor run SCENARIO --out directory`` writes for this run:
        ``metrics.json``, ``timeseries.csv``, ``events.json``, ``log.mcap`` and
        ``report.html``, and with ``figures`` (``--figures``) ``figures/*.png``, the folder
        built whole as the command builds it (an earlier result there is replaced only with
        ``overwrite``). Returns the folder.

        Raises
        ------
        flatfloor.errors.FlatfloorError : the folder holds an earlier result (without
            ``overwrite``), files flatfloor did not write, or cannot be written.
        """
        with OutputFolder(directory, f"run {self.scenario}", overwrite=overwrite) as folder:
            for name in DATA_FILES:
                shutil.copyfile(Path(self._folder.name) / name, folder.building / name)
            write_views(self._recorded, folder.building, label=folder.path.name,
                        source=Path(directory) / "log.mcap", figures=figures)
            return folder.commit()

    def __repr__(self) -> str:
        m = self.metrics
        return (f"<Run {self.scenario}: e_xy {m['e_xy_m'] * 100:.3g} cm, "
                f"e_θ {m['e_theta_deg']:.3g}°, impulse {m['impulse_Ns']:.4g} N s>")


def run(scenario: str, config: Config | None = None, *, overrides: Sequence[str] = (),
        seed: int = 0) -> Run:
    """Run a scenario in one process (or over Zenoh if the config says so) and return it.

    Parameters
    ----------
    scenario : one of :func:`scenarios` (``circle``, ``line``, ``semicircle``, ``coast`` …)
    config : the configuration (default: the embedded defaults); ``overrides`` apply on top
    overrides : ``KEY=VALUE`` strings, as ``--set``
    seed : the run's seed (sets ``seed``; the same seed gives the same run, bit for bit)

    Raises
    ------
    flatfloor.errors.FlatfloorError : a bad input (one line naming it)
    """
    base = _config.config_to_dict(config) if config is not None else None
    cfg = _config.load_config([], [*overrides, f"seed={int(seed)}"], base=base)
    desc = describe(scenario, cfg)
    folder = tempfile.TemporaryDirectory(prefix="flatfloor-run-")
    try:
        recorded = record(desc, Path(folder.name), argv=["flatfloor.run", scenario])
    except BaseException:
        folder.cleanup()
        raise
    return Run(recorded, folder)


def plan(x_from: ArrayLike, x_to: ArrayLike, duration: float, *, knots: int | None = None,
         config: Config | None = None, overrides: Sequence[str] = ()) -> PlanResult:
    """Plan an optimal trajectory between two states, as ``flatfloor plan``.

    Parameters
    ----------
    x_from, x_to : states, shape (7,) — [x, y, θ, ẋ, ẏ, θ̇, ω_w] in [m, m, rad, m/s, m/s,
        rad/s, rad/s]
    duration : [s]
    knots : collocation knots (default ``planner.knots``)
    config, overrides : as for :func:`run`

    Returns
    -------
    PlanResult : ``trajectory`` (t, x, u, dx), ``cost``, ``solve_time_s``, ``iterations``,
        ``status``; ``save(path)`` writes the ``flatfloor plan`` JSON
    """
    base = _config.config_to_dict(config) if config is not None else None
    cfg = _config.load_config([], list(overrides), base=base)
    planner = Planner(cfg.platform.to_platform(), cfg.planner, cfg.floor.area)
    return planner.plan(np.asarray(x_from, dtype=float), np.asarray(x_to, dtype=float),
                        float(duration), knots=knots)
