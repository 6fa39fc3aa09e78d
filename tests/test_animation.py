"""Walk animations (synth.experiments.animation): the frames, and the page in Chromium.

The frames are checked against the model's own functions; the page is loaded by headless
Chromium (Debian's ``chromium``, installed by ``.ci/run``) from a file URL with the
network off, driven over the DevTools protocol on a pipe: the scene must appear (robot
pixels in its leg colour, unlike an empty page), the browser's animation must hold one
key frame per sample, and seeking must show the pose of that time.
"""

from __future__ import annotations

import base64
import importlib
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from PIL import Image
from scipy.spatial.transform import Rotation

from modelgen.build import resolve_spec
from synth.cli import EXIT_USAGE, main
from synth.control.observer import MeasurementModel, high_gain_observer
from synth.design.results import stored_design
from synth.errors import InvalidInput
from synth.experiments import PAPER_FORCE, Push, push_walk, velocity_error_walk
from synth.experiments.animation import (
    DISPLAY_FPS,
    LEG_COLOURS,
    WalkAnimation,
    animate_steps,
    animate_walk,
    write_html,
)
from synth.experiments.replays import perturbed_animation
from synth.experiments.robustness import (
    LoopFiles,
    RobustnessResult,
    RobustnessSettings,
    RunSpec,
    execute,
    loop_context,
    replay,
)
from synth.experiments.run_record import load_run
from synth.gaits.orbit import load_orbit
from synth.sim.hybrid import simulate

#: Observer bandwidths (rad/s) of fivelink's walks, as in tests/test_experiments.py: the
#: stable one, and one too slow for the 90 % velocity error (the walk falls in step 3).
BANDWIDTH, SLOW_BANDWIDTH = 40.0, 8.0
STEPS = 4
#: The browser holds the poses as float32: 2^-24 relative, of positions up to a few m.
FLOAT32_ATOL = 1e-5
#: The trace's own state at its samples vs the frames that fall on them (interpolation
#: at a sample returns it; the body frames repeat the model's points to round-off).
TRACE_ATOL = 1e-9
VIEW = (640, 480)
#: A robot pixel: the first leg's colour, lit (red well above green and blue).
MIN_ROBOT_PIXELS = 200

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="Chromium runs on Linux only")


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    assert path, "chromium is missing: apt-get install -y chromium (.ci/run does this)"
    return path


class Browser:
    """Headless Chromium driven over the DevTools protocol on a pipe (fds 3 and 4)."""

    def __init__(self, width: int, height: int) -> None:
        self.profile = tempfile.mkdtemp(prefix="hzd-chromium-")
        commands_in, self._commands = os.pipe()
        self._replies, replies_out = os.pipe()

        def child() -> None:
            a, b = os.dup(commands_in), os.dup(replies_out)
            os.dup2(a, 3)
            os.dup2(b, 4)

        flags = [
            "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--no-first-run", "--no-proxy-server", f"--user-data-dir={self.profile}",
            f"--window-size={width},{height}", "--remote-debugging-pipe", "about:blank",
        ]  # fmt: skip
        self.proc = subprocess.Popen(
            [_chromium(), *flags], preexec_fn=child, close_fds=False,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        os.close(commands_in)
        os.close(replies_out)
        self._buffer = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []
        pages = [t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page"]
        attached = self.call("Target.attachToTarget", targetId=pages[0]["targetId"], flatten=True)
        self.session = attached["sessionId"]
        self.page(
            "Emulation.setDeviceMetricsOverride",
            width=width, height=height, deviceScaleFactor=1, mobile=False,
        )  # fmt: skip

    def call(self, method: str, session: str | None = None, **params: Any) -> Any:
        self._id += 1
        message: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session:
            message["sessionId"] = session
        os.write(self._commands, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self._buffer:
                chunk = os.read(self._replies, 1 << 20)
                assert chunk, f"chromium closed the DevTools pipe during {method}"
                self._buffer += chunk
            raw, self._buffer = self._buffer.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                assert "error" not in reply, f"{method}: {reply['error']}"
                return reply["result"]
            self.events.append(reply)

    def page(self, method: str, **params: Any) -> Any:
        return self.call(method, session=self.session, **params)

    def evaluate(self, expression: str) -> Any:
        reply = self.page(
            "Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True
        )
        assert "exceptionDetails" not in reply, reply["exceptionDetails"]
        return reply["result"].get("value")

    def open(self, path: Path, ready: str = "true") -> None:
        """Load ``path`` offline and wait until the page is complete and ``ready`` holds."""
        self.page("Network.enable")
        self.page(
            "Network.emulateNetworkConditions",
            offline=True, latency=0, downloadThroughput=-1, uploadThroughput=-1,
        )  # fmt: skip
        self.page("Page.navigate", url=path.absolute().as_uri())
        deadline = time.monotonic() + 60.0
        while not self.evaluate(f"document.readyState === 'complete' && ({ready})"):
            assert time.monotonic() < deadline, f"{path.name}: not loaded ({ready})"
            time.sleep(0.05)

    def screenshot(self) -> np.ndarray:
        self.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
        data = self.page("Page.captureScreenshot", format="png")["data"]
        return np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB"))

    def seek(self, t: float) -> None:
        """Pause and move meshcat's animation to clip time ``t`` (s)."""
        self.evaluate(f"viewer.animator.pause(); viewer.animator.seek({t!r});")

    def requested_urls(self) -> list[str]:
        return [
            e["params"]["request"]["url"]
            for e in self.events
            if e.get("method") == "Network.requestWillBeSent"
        ]

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    b = Browser(*VIEW)
    yield b
    b.close()


@pytest.fixture(scope="module")
def fivelink() -> dict[str, Any]:
    model = importlib.import_module("generated.fivelink").model
    orbit = load_orbit(model)
    measurement = MeasurementModel(model.bodies, ("pitch",))
    q0 = orbit.x0[: model.n_q]
    observer = high_gain_observer(orbit.controller, measurement, q0, BANDWIDTH)
    push = Push(force=(0.0, 10.0, 0.0), step=2)
    return {
        "model": model,
        "spec": resolve_spec("fivelink"),
        "orbit": orbit,
        "walk": push_walk(model, observer, orbit, steps=STEPS, push=push),
        "slow": high_gain_observer(orbit.controller, measurement, q0, SLOW_BANDWIDTH),
    }


@pytest.fixture(scope="module")
def biped3d() -> dict[str, Any]:
    model = importlib.import_module("generated.biped3d").model
    orbit = load_orbit(model)
    _, observer, _ = stored_design(orbit)
    assert observer is not None
    return {
        "model": model,
        "spec": resolve_spec("biped3d"),
        "walk": push_walk(model, observer, orbit, steps=STEPS, push=Push(step=2)),
    }


def _points(anim: WalkAnimation, spec: Any, frame: int) -> dict[str, np.ndarray]:
    """World positions of the named points from the animation's body poses."""
    out = {}
    for p in spec.points:
        b = anim.bodies.index(p.body)
        R = Rotation.from_quat(anim.quaternions[frame, b]).as_matrix()
        out[p.name] = anim.positions[frame, b] + R @ np.asarray(p.position)
    return out


# ---------------------------------------------------------------------- the frames
def test_frames_sample_the_walk_at_the_display_rate(fivelink: dict[str, Any]) -> None:
    model, spec, res = fivelink["model"], fivelink["spec"], fivelink["walk"]
    anim = animate_walk(model, spec, res)
    trace = res.trace
    end = trace.t[-1]
    grid = np.arange(int(np.floor(end * DISPLAY_FPS)) + 1) / DISPLAY_FPS
    expected = grid if end - grid[-1] < 1e-9 else np.append(grid, end)
    assert_allclose(anim.t, expected, rtol=0, atol=1e-12)
    assert anim.positions.shape == (anim.frames, len(anim.bodies), 3)
    assert anim.duration == pytest.approx(end)
    # the first and last frames are trace samples: the model's points and the COM there
    for frame, sample in ((0, 0), (anim.frames - 1, trace.t.size - 1)):
        k = int(trace.step[sample])
        ref = model.points(trace.domain[k], trace.x[sample, : model.n_q])
        got = _points(anim, spec, frame)
        for name in model.points_names:
            assert_allclose(got[name], ref[name] + trace.feet[k], rtol=0, atol=TRACE_ATOL)
        assert_allclose(anim.com[frame], trace.com[sample], rtol=0, atol=TRACE_ATOL)


#: The compass's passive gait at its slope, near its period-one fixed point
#: (tests/test_compass_gait.py finds it from a rough guess): ``(th1, th2, dth1, dth2)``.
COMPASS_START = (0.27102868, -0.54205736, -1.09238359, 0.71500964)


def _passive_or_driven(name: str) -> tuple[Any, Any, str, np.ndarray]:
    """A model, its feedback (``None``: passive) and a start on its gait."""
    model = importlib.import_module(f"generated.{name}").model
    if name == "compass":
        return model, None, model.domains[0], np.array(COMPASS_START)
    orbit = load_orbit(model)
    return model, orbit.controller, orbit.domain, orbit.x0


@pytest.mark.parametrize("name", ["fivelink", "compass"])
def test_steps_animate_their_dense_trajectories(name: str) -> None:
    """From simulated steps, any model: every frame is the model at the trajectory's
    state, and a planar model stays in its plane (world x = 0)."""
    model, feedback, domain, x0 = _passive_or_driven(name)
    spec = resolve_spec(name)
    sim = simulate(model, feedback, domain, x0, steps=2)
    anim = animate_steps(model, spec, sim.steps, fps=60.0)
    assert anim.t[-1] == pytest.approx(sim.t)
    assert_allclose(anim.positions[..., 0], 0.0, rtol=0, atol=TRACE_ATOL)
    assert_allclose(anim.com[:, 0], 0.0, rtol=0, atol=TRACE_ATOL)
    foot = np.zeros(3)
    for rec in sim.steps:
        frames = np.flatnonzero((anim.t >= rec.t_start) & (anim.t < rec.t_impact))
        for f in frames[:: max(1, frames.size // 5)]:
            ref = model.points(rec.domain, rec.trajectory(anim.t[f])[: model.n_q])
            got = _points(anim, spec, f)
            for name in model.points_names:
                assert_allclose(got[name], ref[name] + foot, rtol=0, atol=TRACE_ATOL)
        d = spec.domain(rec.domain)
        pts = model.points(rec.domain, rec.x_minus[: model.n_q])
        foot = foot + pts[d.swing] - pts[d.stance]


def test_fall_and_push_are_named(fivelink: dict[str, Any], tmp_path: Path) -> None:
    f = fivelink
    fell = velocity_error_walk(f["model"], f["slow"], f["orbit"], steps=STEPS)
    assert fell.failure is not None
    page = write_html(animate_walk(f["model"], f["spec"], fell), tmp_path / "fell.html")
    text = page.read_text()
    assert f"fell in step {fell.failure.step}: {fell.failure.error}" in text
    # the last frame is the state at the fall (here at an impact: the same pose), its
    # stance foot where the last step put it
    anim = animate_walk(f["model"], f["spec"], fell)
    assert fell.failure.x is not None and anim.t[-1] == fell.failure.t
    assert fell.trace is not None
    ref = f["model"].points(fell.failure.domain, fell.failure.x[: f["model"].n_q])
    got = _points(anim, f["spec"], anim.frames - 1)
    for name in f["model"].points_names:
        assert_allclose(got[name], ref[name] + fell.trace.feet[-1], rtol=0, atol=TRACE_ATOL)
    pushed = animate_walk(f["model"], f["spec"], f["walk"])
    assert pushed.push is not None and "push 10 N at com in step 2" in pushed.caption[1]
    with pytest.raises(InvalidInput, match="fps"):
        animate_walk(f["model"], f["spec"], f["walk"], fps=0.0)


# ---------------------------------------------------------------------- in the browser
def _robot_pixels(image: np.ndarray) -> int:
    """Pixels of the first leg's colour (red, lit or shaded)."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    assert LEG_COLOURS[0] == 0xD62728  # the test's notion of "red"
    return int(np.count_nonzero((r > 110) & (r > 2 * g) & (r > 2 * b)))


def _page_animation(name: str, request: pytest.FixtureRequest) -> tuple[WalkAnimation, Any]:
    """The animation a page test loads, and the model's spec: a walk, or passive steps."""
    if name == "compass":  # passive: its simulated steps, no friction cone
        model, _, domain, x0 = _passive_or_driven(name)
        sim = simulate(model, None, domain, x0, steps=STEPS)
        return animate_steps(model, resolve_spec(name), sim.steps), resolve_spec(name)
    walked = request.getfixturevalue(name)
    spec = walked["spec"]
    return animate_walk(walked["model"], spec, walked["walk"], friction=0.6), spec


@pytest.mark.parametrize("name", ["fivelink", "biped3d", "compass"])
def test_page_shows_the_walk(
    name: str, request: pytest.FixtureRequest, browser: Browser, tmp_path: Path
) -> None:
    anim, spec = _page_animation(name, request)
    page = write_html(anim, tmp_path / f"walk_{name}.html")
    empty = tmp_path / "empty.html"
    empty.write_text("<!DOCTYPE html><html><body></body></html>")
    browser.open(empty)
    blank = browser.screenshot()

    browser.open(page, "typeof viewer !== 'undefined' && viewer.animator.actions.length > 0")
    assert all(u.startswith(("file:", "data:", "about:")) for u in browser.requested_urls())
    counts = browser.evaluate(
        "viewer.animator.actions.map(a => a._clip.tracks.map(t => [t.name, t.times.length]))"
    )
    poses = [n for clip in counts for t, n in clip if t in (".position", ".quaternion")]
    assert len(poses) >= 2 * len(anim.bodies)
    assert set(poses) == {anim.frames}, counts
    duration = browser.evaluate("viewer.animator.duration")
    assert duration == pytest.approx(anim.duration, abs=FLOAT32_ATOL)

    base = anim.bodies.index(spec.base_body)
    shots = []
    for frame in (anim.frames // 3, 2 * anim.frames // 3):
        browser.seek(float(anim.t[frame] - anim.t[0]))
        shots.append(browser.screenshot())
        where = browser.evaluate(
            "(() => { const p = viewer.scene_tree.find(['meshcat', 'walk', 'robot', "
            f"'{anim.bodies[base]}']).object.position; return [p.x, p.y, p.z]; }})()"
        )
        assert_allclose(where, anim.positions[frame, base], rtol=0, atol=FLOAT32_ATOL)
    first, second = shots
    assert first.shape == blank.shape == (VIEW[1], VIEW[0], 3)
    assert np.count_nonzero(np.any(first != blank, axis=-1)) > first.size // 6
    assert _robot_pixels(blank) == 0
    assert _robot_pixels(first) > MIN_ROBOT_PIXELS and _robot_pixels(second) > MIN_ROBOT_PIXELS
    assert np.count_nonzero(np.any(first != second, axis=-1)) > MIN_ROBOT_PIXELS


# ---------------------------------------------------------------------- synth animate
#: Friction coefficient of fivelink's run: its xi0 walks slip at the default 0.6 in step 1.
FIVELINK_MU = 2.0
#: Backward (-y) pushes (N) tried in turn until one topples biped3d in its pushed step.
TOPPLING_PUSHES = (400.0, 800.0, 1600.0)


def _one_line_error(code: int, out: str, err: str, says: str) -> None:
    """Exit code 2, nothing on stdout, the progress lines, then one error line."""
    lines = err.strip().splitlines()
    assert code == EXIT_USAGE and out == "" and "Traceback" not in err
    assert sum(ln.startswith("synth: error:") for ln in lines) == 1
    assert lines[-1].startswith("synth: error: ") and says in lines[-1], err


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _animate(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    return _main(["animate", *argv], capsys)


def test_animate_a_fresh_push(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    page = tmp_path / "push.html"
    argv = ["fivelink", "--push", "0,10,0", "--step", "2", "--steps", str(STEPS), "-o", str(page),
            "--json"]  # fmt: skip
    code, out, err = _animate(argv, capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["file"] == str(page.absolute()) and summary["bytes"] == page.stat().st_size
    assert summary["caption"][1].startswith("push 10 N at com in step 2")
    assert f"push: {STEPS} of {STEPS} steps" in page.read_text()
    assert summary["frames"] == int(np.floor(summary["duration"] * DISPLAY_FPS)) + 2
    for stage in ("model", "orbit", "walk", "page"):
        assert f"  {stage}" in err


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["nosuchrobot"], "nosuchrobot: unknown model"),
        (["fivelink", "--push", "1,2"], "argument --push: need FX,FY,FZ"),
        (["fivelink", "--push", "1,x,3"], "argument --push: need FX,FY,FZ"),
        (["fivelink", "--experiment", "nope"], "no experiment 'nope'"),
        (["fivelink", "--experiment", "push", "--push", "1,2,3"], "choose one walk"),
        (["compass"], "compass: has no actuators"),
    ],
)
def test_animate_refuses_bad_input(
    argv: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """One line, exit code 2, no file (not even a temporary one)."""
    code, out, err = _animate([*argv, "--steps", "1", "-o", str(tmp_path / "x.html")], capsys)
    _one_line_error(code, out, err, says)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def measured(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A small robustness measurement of biped3d's stored design, run without a cluster."""
    model = importlib.import_module("generated.biped3d").model
    files = LoopFiles.of(model)
    settings = RobustnessSettings(
        epsilons=(1e-2,), n=1, modes=("all",), feedbacks=("observer",), strides=2,
        push_step=2, push_strides=2, push_map_strides=2,
    )  # fmt: skip
    ctx = loop_context(files, settings.observer_bandwidth, None)
    basin = execute(files, settings, RunSpec("basin", "observer", 2, eps=1e-2, mode="all"))
    paper = execute(files, settings, RunSpec("push", "observer", 2, force=PAPER_FORCE))
    for force in TOPPLING_PUSHES:
        fall = execute(files, settings, RunSpec("map", "observer", 2, force=(0.0, -force, 0.0)))
        if fall.failure is not None:
            break
    result = RobustnessResult(
        model=model.name, source=ctx.source, settings=settings, lineage=ctx.lineage,
        basin={}, basin_runs=(basin,), push_tolerance={}, push_runs=(), paper_push=paper,
        push_map=(fall,), orbit_peak_torque=ctx.orbit.peak_torque,
        stride_steps=ctx.stride_steps, modulo_yaw=ctx.modulo_yaw,
    )  # fmt: skip
    path = tmp_path_factory.mktemp("robustness") / "robustness.json"
    path.write_text(json.dumps(result.to_json()))
    return {"path": path, "result": result, "fall": fall, "basin": basin}


def test_animate_a_robustness_run_that_fell(
    measured: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The replayed run is the recorded one: the same strides and the same fall."""
    fall = measured["fall"]
    assert fall.failure is not None  # the push topples it, or this test checks nothing
    page = tmp_path / "fell.html"
    argv = ["biped3d", "--robustness-run", "push_map:0", "--robustness-file",
            str(measured["path"]), "-o", str(page), "--json"]  # fmt: skip
    code, out, err = _animate(argv, capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["failure"]["step"] == fall.failure["step"]
    assert summary["failure"]["error"] == fall.failure["error"]
    assert summary["failure"]["t"] == pytest.approx(fall.failure["t"], rel=0, abs=1e-9)
    text = page.read_text()
    assert f"fell in step {fall.failure['step']}: {fall.failure['error']}" in text
    assert f"push {-fall.spec.force[1]:.4g} N at com in step 2" in text
    # the flat index names the same run: basin, push_tolerance, push_map, paper_push
    again = tmp_path / "again.html"
    argv[2], argv[6] = "1", str(again)
    assert _animate(argv, capsys)[0] == 0
    assert again.read_text() == text.replace("robustness push_map:0 ", "robustness 1 ")


def test_replay_is_the_recorded_run(measured: dict[str, Any]) -> None:
    model = importlib.import_module("generated.biped3d").model
    basin, settings = measured["basin"], measured["result"].settings
    run = replay(LoopFiles.of(model), settings, basin.spec)
    assert run.failure is None and run.window is None
    assert run.distances == basin.distances and len(run.records) == 2 * basin.strides


@pytest.mark.parametrize("ref", ["basin:1", "push_map:9", "7", "nosuch:0", "basin:x"])
def test_animate_refuses_unknown_runs(
    ref: str, measured: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["biped3d", "--robustness-run", ref, "--robustness-file", str(measured["path"]),
            "-o", str(tmp_path / "x.html")]  # fmt: skip
    code, out, err = _animate(argv, capsys)
    _one_line_error(code, out, err, "basin:0-0, push_tolerance:0--1, push_map:0-0, paper_push:0-0")
    assert list(tmp_path.iterdir()) == []


def test_animate_an_experiment_of_a_stored_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``synth run`` links an animation of each walk; ``synth animate --results`` walks
    one again from the run's record: the same page, byte for byte."""
    out = tmp_path / "results"
    argv = ["run", "fivelink", "--steps", "2", "--mu", str(FIVELINK_MU), "--out", str(out)]
    code, _, err = _main(argv, capsys)
    assert code == 0, err
    record = load_run(out)
    assert set(record.animations) == set(record.experiments)  # fivelink walks them all
    report = (out / "report.md").read_text()
    assert "[velocity_error](walk_velocity_error.html): the paper's fig. 6" in report
    again = tmp_path / "again.html"
    argv = ["fivelink", "--results", str(out), "--experiment", "push", "-o", str(again)]
    code, _, err = _animate(argv, capsys)
    assert code == 0, err
    assert again.read_text() == (out / record.animations["push"]).read_text()
    # a run of other files is refused
    stale = json.loads((out / "result.json").read_text())
    stale["lineage"]["orbit_hash"] = "0" * 64
    (out / "result.json").write_text(json.dumps(stale))
    code, stdout, err = _animate([*argv[:-1], str(tmp_path / "stale.html")], capsys)
    _one_line_error(code, stdout, err, "made from another build, orbit or design")
    assert not (tmp_path / "stale.html").exists()


@pytest.mark.parametrize(("cone", "contact"), [(True, False), (False, True), (False, False)])
def test_overlays_are_optional(cone: bool, contact: bool) -> None:
    """The friction cone (with its disc) and the contact marker are drawn when asked."""
    model = importlib.import_module("generated.fivelink").model
    anim = perturbed_animation(
        model, resolve_spec("fivelink"), load_orbit(model), steps=1, mu=FIVELINK_MU,
        cone=cone, contact=contact,
    )  # fmt: skip
    paths = {c["path"] for c in anim.commands() if c["type"] == "set_object"}
    assert ("/meshcat/walk/stance/cone" in paths) == cone
    assert ("/meshcat/walk/stance/disc" in paths) == (cone or contact)


def test_animate_an_observer_without_yaw(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The figs. 4-5 walks of an observer without the IMU yaw angles are experiments too."""
    page = tmp_path / "no_yaw.html"
    argv = ["biped3d", "--experiment", "no_yaw", "--steps", "2", "-o", str(page), "--json"]
    code, out, err = _animate(argv, capsys)
    assert code == 0, err
    assert json.loads(out)["walk"].startswith("no_yaw: ") and page.is_file()
