"""What the run's and the sweep's figures show: the wheel-speed axis on the data, along- and
cross-track errors, the run's title line, the valves' directions, histograms on their data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from flatfloor.analysis.figures import (
    FigureLabel,
    plot_errors,
    plot_thrusters,
    plot_wheel,
    save_figures,
    track_errors,
    valve_labels,
)
from flatfloor.analysis.result import SimResult
from flatfloor.campaign.criteria import Criterion
from flatfloor.campaign.plots import plot_histogram, plot_scatter
from flatfloor.config import load_config
from flatfloor.running.description import describe

LIMIT = 62.83185307179586


def _result(n: int = 200, wheel: float = 0.3, ref_v: tuple[float, float] = (0.1, 0.0),
            ref_theta: float = 0.0, offset: tuple[float, float] = (0.0, 0.0)) -> SimResult:
    t = np.arange(n) * 0.1
    ref = np.zeros((n, 7))
    ref[:, 0] = ref_v[0] * t
    ref[:, 1] = ref_v[1] * t
    ref[:, 2] = ref_theta
    ref[:, 3], ref[:, 4] = ref_v
    x = ref.copy()
    x[:, 0] += offset[0]
    x[:, 1] += offset[1]
    x[:, 6] = wheel * np.sin(t)
    u = np.zeros((n, 9))
    u[::5, 3] = 1.0
    return SimResult(t, x, ref, np.full_like(x, np.nan), x.copy(), u, {})


@pytest.mark.parametrize(("ref_v", "theta", "along", "cross"), [
    ((0.1, 0.0), 0.0, 0.01, 0.02),       # moving +x: ahead is +x, left is +y
    ((0.0, 0.2), 0.0, 0.02, -0.01),      # moving +y: ahead is +y, left is −x
    ((-0.1, 0.0), 1.0, -0.01, -0.02),    # moving −x: the heading does not matter
    ((0.0, 0.0), math.pi / 2, 0.02, -0.01),  # at rest: the reference's body axes
    ((0.0, 0.0), 0.0, 0.01, 0.02),
])
def test_track_errors_split_along_the_motion(ref_v: tuple[float, float], theta: float,
                                             along: float, cross: float) -> None:
    along_e, cross_e = track_errors(_result(ref_v=ref_v, ref_theta=theta, offset=(0.01, 0.02)))
    assert np.allclose(along_e, along)
    assert np.allclose(cross_e, cross)
    # the split keeps the error's length
    assert np.allclose(np.hypot(along_e, cross_e), math.hypot(0.01, 0.02))


def test_track_errors_without_a_reference_are_nan() -> None:
    r = _result()
    r.x_ref[:] = np.nan
    along, cross = track_errors(r)
    assert np.isnan(along).all() and np.isnan(cross).all()


def test_error_figure_has_along_and_cross_track() -> None:
    fig = plot_errors(_result(offset=(0.01, 0.02)))
    labels = [line.get_label() for ax in fig.axes for line in ax.get_lines()]
    assert "along-track (+ ahead)" in labels and "cross-track (+ left)" in labels
    assert [ax.get_ylabel() for ax in fig.axes] == ["e_xy [cm]", "error [cm]", "e_θ [deg]"]


def _speed_axes(fig: Figure):  # noqa: ANN202 - a matplotlib Axes
    return fig.axes[1]


def test_wheel_axis_spans_the_data_and_notes_a_far_limit() -> None:
    ax = _speed_axes(plot_wheel(_result(wheel=0.3), speed_limit=LIMIT))
    lo, hi = ax.get_ylim()
    assert -0.5 < lo < -0.3 and 0.3 < hi < 0.5  # the data, a margin, not ±62.8
    assert not any("limit" in str(lab) for lab in ax.get_legend_handles_labels()[1])
    assert any("limit ±62.8 rad/s (off the scale)" in t.get_text() for t in ax.texts)


def test_wheel_limit_lines_in_the_legend_when_near() -> None:
    ax = _speed_axes(plot_wheel(_result(wheel=40.0), speed_limit=LIMIT))
    lo, hi = ax.get_ylim()
    assert lo < -LIMIT and hi > LIMIT
    assert "limit ±62.8 rad/s" in ax.get_legend_handles_labels()[1]
    assert not ax.texts


def test_wheel_without_a_limit() -> None:
    ax = _speed_axes(plot_wheel(_result(wheel=2.0)))
    assert ax.get_ylim()[1] < 3.0 and not ax.texts


def test_valve_labels_of_the_esa_layout() -> None:
    platform = load_config([], []).platform.to_platform()
    assert valve_labels(platform) == ["f0 +y ↺", "f1 −y ↻", "f2 −x ↺", "f3 +x ↻",
                                      "f4 −y ↺", "f5 +y ↻", "f6 +x ↺", "f7 −x ↻"]


def test_valve_labels_off_the_axes() -> None:
    thrusters = ("platform.thrusters=[{position: [0.3, 0], direction: [1, 1]}, "
                 "{position: [0, 0.3], direction: [0, -1]}, "
                 "{position: [-0.3, 0], direction: [-1, 0]}, "
                 "{position: [0, -0.3], direction: [0, 1]}]")
    cfg = load_config([], [thrusters, f"plant.{thrusters.split('.', 1)[1]}"])
    labels = valve_labels(cfg.platform.to_platform())
    assert labels[0] == "f0 ∠45° ↺"  # at (r, 0) pushing (1, 1): counter-clockwise
    assert labels[2] == "f2 −x"  # along its arm: no torque


def test_thruster_rows_named_by_the_label() -> None:
    r = _result()
    platform = load_config([], []).platform.to_platform()
    ax = plot_thrusters(r, valves=valve_labels(platform))
    assert [t.get_text() for t in ax.get_yticklabels()][:2] == ["f0 +y ↺", "f1 −y ↻"]
    ax = plot_thrusters(r, valves=["too", "few"])  # not one per valve: the plain names
    assert [t.get_text() for t in ax.get_yticklabels()][0] == "f0"


def test_label_text_and_meta() -> None:
    label = FigureLabel.of_run("circle", ["configs/a.yaml", Path("/x/b.yaml")], 7)
    assert label.text == "circle · config a.yaml, b.yaml · seed 7"
    assert FigureLabel("coast", (), 0).text == "coast · no config file · seed 0"
    assert FigureLabel.of_meta({FigureLabel.META_KEY: label}) is label
    assert FigureLabel.of_meta({"scenario": "line", "seed": 3}) == FigureLabel("line", (), 3)
    assert FigureLabel.of_meta({"events": []}) is None


def test_every_figure_titled_with_the_run(tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    titles: dict[str, str] = {}
    original = Figure.savefig

    def savefig(self: Figure, fname: object, **kw: object) -> None:
        titles[Path(str(fname)).name] = self.get_suptitle()
        original(self, fname, **kw)

    monkeypatch.setattr(Figure, "savefig", savefig)
    platform = load_config([], []).platform.to_platform()
    label = FigureLabel.of_run("circle", ["configs/esa_platform.yaml"], 3, platform)
    r = _result()
    r.meta[FigureLabel.META_KEY] = label
    paths = save_figures(r, tmp_path, LIMIT)
    assert len(paths) == 6 and all(p.is_file() for p in paths)
    assert len(titles) == 6
    assert set(titles.values()) == {"circle · config esa_platform.yaml · seed 3"}
    titles.clear()
    save_figures(_result(), tmp_path / "plain", LIMIT, names=("errors",))
    assert list(titles.values()) == [""]  # nothing said of the run: no title


def test_description_keeps_the_config_files() -> None:
    desc = describe("circle", load_config([], []), config_files=["configs/x.yaml"])
    assert desc.config_files == ("configs/x.yaml",)
    assert describe("circle", load_config([], [])).config_files == ()


def test_histogram_on_its_data_when_the_bound_is_far() -> None:
    v = 0.004 + 0.001 * np.random.default_rng(0).standard_normal(50)
    ax = plot_histogram(v, "e_xy_m", criteria=[Criterion("e_xy_m", "<", 0.05)])
    lo, hi = ax.get_xlim()
    assert lo > v.min() - 0.001 and hi < v.max() + 0.001  # not stretched to 0.05
    assert "< 0.05 →" in ax.get_title(loc="right")


def test_histogram_reaches_a_near_bound() -> None:
    v = 0.004 + 0.001 * np.random.default_rng(0).standard_normal(50)
    bound = float(v.max()) + 0.1 * float(np.ptp(v))  # just beyond the data
    ax = plot_histogram(v, "e_xy_m", criteria=[Criterion("e_xy_m", "<", bound)])
    assert ax.get_xlim()[1] > bound
    assert f"< {bound:g}" in ax.get_legend_handles_labels()[1]
    assert ax.get_title(loc="right") == ""


def test_scatter_on_its_data_when_the_bound_is_far() -> None:
    y = np.linspace(0.002, 0.006, 20)
    ax = plot_scatter(np.arange(20.0), y, [True] * 20, "p", "e_xy_m",
                      criteria=[Criterion("e_xy_m", "<", 0.05)])
    assert ax.get_ylim()[1] < 0.01
    assert "< 0.05 ↑" in ax.get_title(loc="right")
