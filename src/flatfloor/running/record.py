"""A run recorded into an output folder as it goes, then its figures and report.

:func:`record` writes ``log.mcap`` (every topic, ROS 2 encoding; ``log.partial.mcap`` until
the run is complete), ``timeseries.csv`` (streamed), ``metrics.json`` and ``events.json``;
:func:`write_views` adds ``report.html`` (its plots drawn in the browser) and, when asked,
``figures/*.png``. ``flatfloor run`` does both into ``--out``; :func:`flatfloor.run` records
into a temporary folder and :meth:`flatfloor.api.Run.save` writes the views where it is
asked to, so the two give the same files.

``folder`` is the building folder of an :class:`~flatfloor.io.folder.OutputFolder`, which
decides what becomes of it when a run does not finish: a bad input
(:class:`~flatfloor.errors.FlatfloorError`) drops it; a node that failed or was lost keeps
what ran (log, timeseries, metrics, events: :class:`~flatfloor.running.outcome.NodeFailure`);
anything else (Ctrl-C, SIGTERM, a crash) keeps the partial log and the rows so far, the log
saying how the run ended.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flatfloor.analysis.effort import EffortModel, FloorLoad
from flatfloor.analysis.figure_worker import FigureWorker
from flatfloor.analysis.figures import save_figures
from flatfloor.analysis.recorder import KEEP_SAMPLES
from flatfloor.config import config_to_dict
from flatfloor.errors import FlatfloorError, Terminated
from flatfloor.io.mcap_log import (
    LOG_NAME,
    PARTIAL_LOG_NAME,
    McapLog,
    Sink,
    TopicLogger,
    start_metadata,
    versions,
)
from flatfloor.io.outputs import TimeseriesWriter, write_json, write_timeseries
from flatfloor.io.report import ReportRun, geometry_of, write_report
from flatfloor.running.description import RunDescription
from flatfloor.running.execute import execute
from flatfloor.running.outcome import NodeFailure, RunOutcome, run_stream
from flatfloor.sim.floor import FloorMap, load_floor

DATA_FILES = ("metrics.json", "timeseries.csv", "events.json", LOG_NAME)
"""What :func:`record` writes (beside them :func:`write_views` writes figures/ and
report.html)."""


@dataclass
class RecordedRun:
    """A run whose data files are in ``folder``.

    Attributes
    ----------
    desc : the run's description
    outcome : its result (the samples kept for figures and the report) and metrics
    folder : where :data:`DATA_FILES` are
    floor : the floor map it ran on
    topics : the log's topics: name → (ROS 2 type, message count)
    figures : the figures written by :func:`write_views` (empty before)
    """

    desc: RunDescription
    outcome: RunOutcome
    folder: Path
    floor: FloorMap
    topics: dict[str, tuple[str, int]]
    figures: list[Path] = field(default_factory=list)

    @property
    def events(self) -> list[dict[str, Any]]:
        return list(self.outcome.result.meta.get("events", []))


def record(
    desc: RunDescription,
    folder: Path,
    *,
    floor: FloorMap | None = None,
    sinks: Sequence[Sink] = (),
    on_sample: Callable[[int], None] | None = None,
    figure_worker: FigureWorker | None = None,
    argv: list[str] | None = None,
) -> RecordedRun:
    """Run ``desc`` and write its data files into ``folder`` (which must exist) as it goes.

    Parameters
    ----------
    desc : the run
    folder : the output folder
    floor : the floor map (default: the one the config names)
    sinks : other places every logged message goes (e.g. the live view)
    on_sample : called with the time [ns] of every logged sample (progress, pacing)
    figure_worker : if given, it is closed when the run fails (the caller closes it
        otherwise)
    argv : the command line recorded in the log (default: ``sys.argv``)
    """
    cfg = desc.cfg
    floor = load_floor(cfg.floor) if floor is None else floor
    config = config_to_dict(cfg)
    partial = folder / PARTIAL_LOG_NAME
    log = McapLog(partial)
    for name, data in start_metadata(config, desc.name, argv).items():
        log.add_metadata(name, data)
    logger = TopicLogger([log, *sinks], desc.period_ns, on_sample=on_sample)
    # In one process the samples stream to timeseries.csv, the metrics and a bounded keeper
    # as the run goes (memory does not grow with the run); a multi-process run hands over
    # every sample at its end.
    streamed = cfg.sim.runtime.type != "zenoh"
    csv = folder / "timeseries.csv"
    stream = run_stream(desc, floor, keep=KEEP_SAMPLES,
                        timeseries=lambda n: TimeseriesWriter(csv, n, background=True),
                        consumers=[logger.log_reference])
    try:
        outcome = execute(desc, floor, on_tick=logger, stream=stream)
        if not streamed:
            logger.log_reference(outcome.result)
        logger.finish()
        m = outcome.metrics
        log.add_metadata("flatfloor.run", {
            "status": "complete", "scenario": desc.name,
            "duration_s": repr(m["duration_s"]), "wall_time_s": repr(m["wall_time_s"]),
            "plan_time_s": repr(m["plan_time_s"]),
            "sample_period_s": repr(desc.period_s),
        })
    except NodeFailure as e:  # a node was lost or failed: keep what ran
        log.add_metadata("flatfloor.run", {"status": f"stopped ({e})"})
        log.close()
        if e.outcome is not None:
            _keep(stream, streamed, csv, e.outcome.result, desc.model.n_thrusters)
            write_json(folder / "metrics.json", e.outcome.metrics)
            write_json(folder / "events.json", e.outcome.result.meta.get("events", []))
        else:
            stream.abort()
        _close(figure_worker)
        raise
    except FlatfloorError:  # a bad input: the caller drops the folder
        stream.abort()
        log.close()
        _close(figure_worker)
        raise
    except BaseException as e:  # Ctrl-C, SIGTERM, a crash: the log and rows up to now
        status = ("terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
                  if isinstance(e, KeyboardInterrupt) else f"stopped ({type(e).__name__})")
        log.add_metadata("flatfloor.run", {"status": status})
        log.close()
        try:
            stream.close() if streamed else stream.abort()
        except Exception:  # noqa: BLE001 - the log is what matters now
            stream.abort()
        _close(figure_worker)
        raise
    events = outcome.result.meta.get("events", [])
    log.add_metadata("flatfloor.events", {"json": json.dumps(events)})
    log.close()
    partial.replace(folder / LOG_NAME)
    if streamed:
        stream.close()
    else:
        write_timeseries(csv, outcome.result)
    write_json(folder / "metrics.json", outcome.metrics)
    write_json(folder / "events.json", events)
    return RecordedRun(desc, outcome, folder, floor, log.counts())


def _keep(stream: Any, streamed: bool, csv: Path, result: Any, n_thrusters: int) -> None:
    """``timeseries.csv`` of a run cut short: the rows streamed so far, or those handed over
    (the header alone if there are none)."""
    if streamed:
        stream.close()
    else:
        stream.abort()
    if len(result.t) == 0:
        if not csv.exists():
            TimeseriesWriter(csv, n_thrusters).close()
    elif not streamed:
        write_timeseries(csv, result)


def _close(worker: FigureWorker | None) -> None:
    if worker is not None:
        worker.close()


def write_views(run: RecordedRun, out: Path, figure_worker: FigureWorker | None = None,
                label: str | None = None, source: Path | None = None,
                figures: bool = False) -> list[Path]:
    """Write ``report.html`` of ``run`` into ``out`` (beside the data files, which must be
    there) and, with ``figures``, ``figures/*.png``; return the figures written (none
    without ``figures``). ``figure_worker``: draw the figures in that process (it is closed
    here); ``label``: the run's name in the report (default the folder's); ``source``: the
    log's path the report names (default ``out/log.mcap``)."""
    limit = run.desc.cfg.plant.wheel_speed_limit
    result = run.outcome.result
    paths: list[Path] = []
    try:
        load = FloorLoad.of_run(EffortModel.from_config(run.desc.cfg, run.floor), result.t,
                                result.x)
        if figures and figure_worker is not None:
            paths = figure_worker.save(result, out / "figures", limit, load)
        elif figures:
            paths = save_figures(result, out / "figures", limit, load=load)
    finally:
        _close(figure_worker)
    config = config_to_dict(run.desc.cfg)
    info = {**versions(), "scenario": run.desc.name, "seed": str(run.desc.cfg.seed),
            "source": str(source or out / LOG_NAME), "truth": "/truth/state"}
    report = ReportRun(label or out.resolve().name or run.desc.name, run.outcome.result,
                       run.outcome.metrics, config, info, geometry_of(config),
                       figures={p.stem: p for p in paths}, floor=run.floor, topics=run.topics,
                       load=load)
    write_report([report], out, figures=False)
    run.figures = paths
    return paths
