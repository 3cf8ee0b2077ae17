"""``flatfloor report`` and ``report.html``: metrics reproduced from the log, overlays,
recordings of the platform, bad logs, and the page in a real (headless) Chromium."""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from flatfloor.cli import main
from flatfloor.messages import ros as rt

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARTEFACTS = Path(__file__).resolve().parents[1] / "artefacts"


@pytest.fixture(scope="module")
def circle_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("circle")
    assert main(["run", "circle", "--floor", "default", "--out", str(out), "--quiet",
                 "--set", "scenario.duration=60"]) == 0
    return out


@pytest.fixture(scope="module")
def coast_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("coast")
    assert main(["run", "coast", "--floor", "default", "--out", str(out), "--quiet",
                 "--set", "scenario.duration=20",
                 "--set", "scenario.initial_state=[0.5, 1.5, 0.2, 0.01, 0, 0.02, 0]"]) == 0
    return out


def _page_data(page: str) -> dict:
    return json.loads(page.split('id="flatfloor-data">', 1)[1].split("</script>", 1)[0])


def test_run_writes_log_and_report(circle_run):
    names = {p.name for p in circle_run.iterdir()}
    assert {"metrics.json", "timeseries.csv", "log.mcap", "report.html"} <= names
    assert "figures" not in names  # PNGs only with --figures: the report draws its plots
    assert not any(n.endswith((".tmp", ".partial.mcap")) or n.startswith(".") for n in names
                   if n != ".flatfloor.json")  # the marker of a complete result
    page = (circle_run / "report.html").read_text()
    assert "http://" not in page and "https://" not in page  # nothing fetched from a network
    assert "<script src" not in page and "<link rel=\"stylesheet\"" not in page
    assert page.count("data:image/png;base64,") == 1  # the floor map only
    assert "7.59" in page and "44.4" in page and "51.2" in page  # the paper's Table 2
    for name in ("ground_track", "coordinates", "velocities", "wheel", "errors", "thrusters",
                 "floor_wheel"):
        assert f'data-plot="{name}"' in page
    # the plots' samples are the run's: every sample of this 60 s run, errors in cm
    plots = _page_data(page)["plots"][0]
    ts = np.genfromtxt(circle_run / "timeseries.csv", delimiter=",", names=True)
    assert plots["t"] == pytest.approx(ts["t"], abs=1e-4)
    assert plots["x"] == pytest.approx(ts["x"], abs=1e-5)
    e = 100 * np.hypot(ts["x"] - ts["ref_x"], ts["y"] - ts["ref_y"])
    assert plots["exy"] == pytest.approx(e, abs=1e-4)
    opened = sum(b - a for a, b in plots["valves"][0])  # f0's open time, from its spans
    assert opened == pytest.approx(ts["f0"].sum() * 0.1, abs=1e-3)
    assert plots["load"]["limit"] == pytest.approx(0.047 * 62.83, rel=1e-3)
    assert len(plots["along"]) == len(plots["cross"]) == len(plots["t"])
    assert np.hypot(plots["along"], plots["cross"]) == pytest.approx(plots["exy"], abs=1e-3)
    assert [n.split()[0] for n in plots["valve_labels"]] == [f"f{i}" for i in range(8)]


def test_run_with_figures_flag_writes_the_pngs(tmp_path):
    out = tmp_path / "figs"
    assert main(["run", "coast", "--out", str(out), "--quiet", "--figures",
                 "--set", "scenario.duration=5"]) == 0
    assert {p.name for p in (out / "figures").iterdir()} == {
        f"{n}.png" for n in ("ground_track", "coordinates", "velocities", "wheel", "errors",
                             "thrusters", "floor_wheel")}


@pytest.mark.parametrize("fixture", ["circle_run", "coast_run"])
def test_report_reproduces_the_runs_metrics(fixture, request, tmp_path):
    run = request.getfixturevalue(fixture)
    out = tmp_path / "report"
    assert main(["report", str(run / "log.mcap"), "--out", str(out), "--quiet"]) == 0
    got = json.loads((out / "metrics.json").read_text())
    want = json.loads((run / "metrics.json").read_text())
    assert got == want  # exactly: errors from the messages, stats from /plant/stats
    assert {p.name for p in (out / "figures").iterdir()} >= {
        "ground_track.png", "coordinates.png", "wheel.png", "thrusters.png"}
    # the report of the log plots the samples the run's own report plots
    here = _page_data((out / "report.html").read_text())["plots"][0]
    there = _page_data((run / "report.html").read_text())["plots"][0]
    assert here["t"] == there["t"] and here["x"] == there["x"] and here["exy"] == there["exy"]


def test_two_logs_are_overlaid(circle_run, coast_run, tmp_path):
    out = tmp_path / "both"
    assert main(["report", str(circle_run / "log.mcap"), str(coast_run / "log.mcap"),
                 "--label", "circle", "--label", "coast", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "metrics.json").read_text()) == json.loads(
        (circle_run / "metrics.json").read_text())
    assert json.loads((out / "metrics_2.json").read_text()) == json.loads(
        (coast_run / "metrics.json").read_text())
    figs = {p.name for p in (out / "figures").iterdir()}
    assert {"compare_ground_track.png", "compare_errors.png"} <= figs
    data = _page_data((out / "report.html").read_text())
    assert [r["label"] for r in data["runs"]] == ["circle", "coast"]
    assert len(data["plots"]) == 2  # both runs in every plot


def test_report_of_a_recording_with_standard_types(tmp_path):
    """A recording of the platform, written by the independent mcap_ros2 writer: the pose
    as geometry_msgs/PoseStamped (no truth), our reference and commands. Truth = mocap."""
    from mcap_ros2.writer import Writer

    path = tmp_path / "hw.mcap"
    pose_name = "geometry_msgs/PoseStamped"
    with open(path, "wb") as f:
        w = Writer(f)
        pose_schema = w.register_msgdef(pose_name, rt.schema_text(pose_name))
        ref_name = "flatfloor_msgs/Reference"
        ref_schema = w.register_msgdef(ref_name, rt.schema_text(ref_name))
        for k in range(301):  # 30 s at 10 Hz, 5 cm off the reference in x
            t_ns = k * 100_000_000
            ref = rt.ReferenceState(t_ns, np.array([0.01 * k / 10, 1.5, 0, 0.01, 0, 0, 0]),
                                    np.zeros(9))
            w.write_message("/controller/reference", ref_schema, rt.to_ros(ref), t_ns, t_ns)
            th = 0.02
            pose = {"header": {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9},
                               "frame_id": "world"},
                    "pose": {"position": {"x": ref.x[0] + 0.05, "y": 1.5, "z": 0.0},
                             "orientation": {"x": 0.0, "y": 0.0, "z": np.sin(th / 2),
                                             "w": np.cos(th / 2)}}}
            w.write_message("/mocap/pose", pose_schema, pose, t_ns, t_ns)
        w.finish()
    out = tmp_path / "hw"
    assert main(["report", str(path), "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["e_x_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["e_y_m"] == pytest.approx(0.0, abs=1e-9)
    assert m["e_theta_deg"] == pytest.approx(np.degrees(0.02), rel=1e-9)
    assert m["wall_time_s"] is None and m["impulse_Ns"] == 0.0


def _write_truncated(src: Path, dst: Path) -> None:
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda run, p: p.write_bytes(b"this is no mcap file at all"), "not an MCAP"),
        (lambda run, p: _write_truncated(run / "log.mcap", p), "truncated"),
        (lambda run, p: p.write_bytes(b""), "not an MCAP"),
        (lambda run, p: None, "no such file"),
        (lambda run, p: _log_without_our_topics(p), "no flatfloor topics"),
    ],
)
def test_bad_log_is_a_one_line_error_and_writes_nothing(circle_run, tmp_path, capsys, make,
                                                        fragment):
    path = tmp_path / "bad.mcap"
    make(circle_run, path)
    out = tmp_path / "out"
    assert main(["report", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err and "bad.mcap" in err, err
    assert "Traceback" not in err
    assert not out.exists()


def _log_without_our_topics(path: Path) -> None:
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("std_msgs/String", "string data\n")
        w.write_message("/chatter", schema, {"data": "hello"}, 0, 0)
        w.finish()


def test_log_of_a_run_that_stopped_is_still_reported(circle_run, tmp_path):
    """A log without its summary (the writing process died after some chunks) is read as
    far as it goes."""
    from flatfloor.io.mcap_log import read_log

    data = (circle_run / "log.mcap").read_bytes()
    # cut at the end of the last complete chunk's message indexes: drop DataEnd, summary…
    cut = data.rfind(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")  # the DataEnd record
    assert cut > 0
    stopped = tmp_path / "stopped.mcap"
    stopped.write_bytes(data[:cut])
    log = read_log(stopped)
    assert not log.complete and len(log.topics["/truth/state"].messages) > 100
    out = tmp_path / "out"
    assert main(["report", str(stopped), "--out", str(out), "--quiet"]) == 0


# ----------------------------------------------------------------------------- the browser


class Chromium:
    """A tiny client of the Chrome DevTools Protocol over ``--remote-debugging-pipe``
    (file descriptors 3 and 4 of the browser; messages are JSON ended by a NUL byte)."""

    def __init__(self, user_data_dir: Path) -> None:
        to_r, to_w = os.pipe()  # we write commands, the browser reads fd 3
        from_r, from_w = os.pipe()  # the browser writes fd 4, we read
        # move the child's ends above 4 so that dup2 onto 3 and 4 cannot clobber them
        to_r_hi = fcntl.fcntl(to_r, fcntl.F_DUPFD_CLOEXEC, 10)
        from_w_hi = fcntl.fcntl(from_w, fcntl.F_DUPFD_CLOEXEC, 10)
        os.close(to_r)
        os.close(from_w)

        def child() -> None:
            os.dup2(to_r_hi, 3)
            os.dup2(from_w_hi, 4)

        self.proc = subprocess.Popen(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--no-first-run", "--no-default-browser-check", "--hide-scrollbars",
             f"--user-data-dir={user_data_dir}", "--remote-debugging-pipe", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            preexec_fn=child, close_fds=False,
        )
        os.close(to_r_hi)
        os.close(from_w_hi)
        self._w, self._r = to_w, from_r
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []
        self.session: str | None = None

    def _recv(self, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._r], [], [], left)[0]:
                raise TimeoutError("no answer from chromium")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise ConnectionError("chromium closed the pipe")
            self._buf += chunk
        msg, _, self._buf = self._buf.partition(b"\0")
        return json.loads(msg)

    def call(self, method: str, params: dict | None = None, timeout: float = 30.0,
             session: bool = True) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._recv(timeout)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str, timeout: float = 30.0) -> dict:
        for e in self.events:
            if e.get("method") == method:
                self.events.remove(e)
                return e
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            e = self._recv(deadline - time.monotonic())
            if e.get("method") == method:
                return e
            self.events.append(e)
        raise TimeoutError(method)

    def open_page(self, url: str, width: int, height: int) -> None:
        target = self.call("Target.createTarget", {"url": "about:blank"}, session=False)
        self.session = self.call("Target.attachToTarget",
                                 {"targetId": target["targetId"], "flatten": True},
                                 session=False)["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable")
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        self.call("Page.navigate", {"url": url})
        self.wait_event("Page.loadEventFired")

    def evaluate(self, expression: str) -> object:
        r = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                           "awaitPromise": True})
        if "exceptionDetails" in r:
            raise RuntimeError(r["exceptionDetails"])
        return r["result"].get("value")

    def errors(self) -> list[str]:
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(str(p.get("exceptionDetails")))
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(str(p.get("args")))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(str(p["entry"]))
        return out

    def screenshot(self, path: Path, width: int) -> None:
        metrics = self.call("Page.getLayoutMetrics")
        height = int(metrics["cssContentSize"]["height"])
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        shot = self.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True})
        path.write_bytes(base64.b64decode(shot["data"]))

    def close(self) -> None:
        try:
            self.call("Browser.close", session=False, timeout=5)
        except (OSError, TimeoutError, RuntimeError, ConnectionError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)


def test_report_renders_in_chromium_and_the_replay_plays(circle_run, tmp_path):
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI"):
            pytest.fail("chromium is missing in CI: `make test` installs Debian's chromium")
        pytest.skip("chromium is not installed (make test installs it)")
    browser = Chromium(tmp_path / "profile")
    try:
        browser.open_page((circle_run / "report.html").as_uri(), 1400, 1000)
        assert browser.evaluate("window.flatfloorPlots.names()") == [
            "floor_wheel", "ground_track", "coordinates", "velocities", "wheel", "errors",
            "thrusters"]
        assert browser.evaluate(  # every plot drew its samples on its canvas
            "window.flatfloorPlots.all.every(p => p.drawnPoints > 40 && p.canvas.height > 100)")
        # zoom: a drag across the coordinates zooms every time plot to that span; a
        # double-click shows the whole run again
        full = browser.evaluate("window.flatfloorPlots.get('coordinates').xrange()")
        assert full == pytest.approx([0.0, 60.0], abs=0.2)
        browser.evaluate(
            "(() => { const c = window.flatfloorPlots.get('coordinates').canvas;"
            " c.scrollIntoView(); const r = c.getBoundingClientRect();"
            " const at = (type, f, tgt) => (tgt || c).dispatchEvent(new MouseEvent(type,"
            " {bubbles: true, button: 0, clientX: r.left + 64 + f * (r.width - 78),"
            " clientY: r.top + 60}));"
            " at('mousedown', 0.25); at('mousemove', 0.5); at('mouseup', 0.5, window); })()")
        zoomed = browser.evaluate("window.flatfloorPlots.get('coordinates').xrange()")
        assert zoomed == pytest.approx([15.0, 30.0], abs=0.5)
        assert browser.evaluate("window.flatfloorPlots.get('velocities').xrange()") == zoomed
        assert browser.evaluate("window.flatfloorPlots.get('ground_track').xrange()") != zoomed
        browser.evaluate("window.flatfloorPlots.get('errors').canvas.dispatchEvent("
                         "new MouseEvent('dblclick', {bubbles: true}))")
        assert browser.evaluate("window.flatfloorPlots.get('coordinates').xrange()") == full
        t0 = browser.evaluate("document.getElementById('time').textContent")
        assert t0.startswith("t = 0.0 s")
        browser.evaluate("document.getElementById('play').click()")
        time.sleep(1.0)
        t1 = browser.evaluate("document.getElementById('time').textContent")
        playing_time = browser.evaluate("window.flatfloorReplay.time()")
        assert playing_time > 1.0, (t0, t1)  # 10× speed: about 10 s of the run in 1 s
        assert t1 != t0
        # pause, then scrub to the middle: the time follows the slider
        browser.evaluate("document.getElementById('play').click()")
        browser.evaluate("const s = document.getElementById('scrub'); s.value = 500;"
                         "s.dispatchEvent(new Event('input'))")
        mid = browser.evaluate("window.flatfloorReplay.time()")
        assert mid == pytest.approx(browser.evaluate("window.flatfloorReplay.end") / 2, rel=0.02)
        # show a moment with thrusters firing in the screenshot
        browser.evaluate(
            "const r = JSON.parse(document.getElementById('flatfloor-data').textContent).runs[0];"
            "const k = r.on.findIndex((b, i) => i > r.on.length / 3 && b !== 0);"
            "window.flatfloorReplay.seek(r.t[Math.max(k, 0)])")
        ARTEFACTS.mkdir(exist_ok=True)
        browser.screenshot(ARTEFACTS / "report.png", 1400)
        assert browser.errors() == []
    finally:
        browser.close()
    assert (ARTEFACTS / "report.png").stat().st_size > 50_000


def _log_with_config(path: Path, config: dict) -> None:
    """A short recording (reference and pose, 10 s at 10 Hz) whose metadata holds ``config``
    as a run's log does."""
    from mcap_ros2.writer import Writer

    from flatfloor.io.mcap_log import start_metadata

    with open(path, "wb") as f:
        w = Writer(f)
        for name, record in start_metadata(config, "line", ["flatfloor", "run"]).items():
            w.add_metadata(name, record)
        pose_name, ref_name = "geometry_msgs/PoseStamped", "flatfloor_msgs/Reference"
        pose_schema = w.register_msgdef(pose_name, rt.schema_text(pose_name))
        ref_schema = w.register_msgdef(ref_name, rt.schema_text(ref_name))
        for k in range(101):
            t_ns = k * 100_000_000
            ref = rt.ReferenceState(t_ns, np.array([0.01 * k / 10, 1.5, 0, 0.01, 0, 0, 0]),
                                    np.zeros(9))
            w.write_message("/controller/reference", ref_schema, rt.to_ros(ref), t_ns, t_ns)
            pose = {"header": {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9},
                               "frame_id": "world"},
                    "pose": {"position": {"x": ref.x[0], "y": 1.5, "z": 0.0},
                             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}
            w.write_message("/mocap/pose", pose_schema, pose, t_ns, t_ns)
        w.finish()


@pytest.mark.parametrize("style", ["old", "new"])
def test_report_uses_the_logged_platform_whatever_the_role_sections(tmp_path, style):
    """The report validates only the sections it reads: a log written when the controller,
    modulator and observer sections held the keys of every type (and ``params: {}``) still
    gives its own platform, as a log of today's config does."""
    from flatfloor.config import build_config, config_to_dict
    from flatfloor.errors import ConfigError
    from flatfloor.io.report import _config_model, run_from_log

    config = config_to_dict(build_config(
        {"platform": {"mass": 250.0, "radius": 0.4}, "floor": {"map": "flat"}}))
    if style == "old":
        config["modulator"] = {"type": "sigma_delta", "params": {}, "min_on": 0.1,
                               "min_off": 0.2, "pwm_window": 1.0, "pwpf_gain": 16.0,
                               "pwpf_time_constant": 1.0, "pwpf_on": 0.5, "pwpf_off": 0.1}
        config["controller"] = {**config["controller"], "params": {}}
        config["observer"] = {**config["observer"], "params": {}}
        with pytest.raises(ConfigError, match="not a key of"):
            build_config(config)  # the whole logged config no longer validates
    path = tmp_path / "log.mcap"
    _log_with_config(path, config)
    run = run_from_log(path)
    model = _config_model(run.config)
    assert model.platform.mass == 250.0 and model.plant.mass == 250.0
    assert model.platform.radius == 0.4 and run.geometry.radius == 0.4
    assert model.floor.map == "flat"
    assert main(["report", str(path), "--out", str(tmp_path / "report"), "--quiet"]) == 0
