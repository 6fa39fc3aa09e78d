"""Sec. 6 experiments (synth.experiments): walks, metrics, falls, pushes and figures.

On fivelink (stable stored orbit, 40 rad/s high-gain observer, few steps); the orbit's
start states of a two-domain cycle and the yaw coordinate on biped3d.
"""

from __future__ import annotations

import importlib
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from modelgen.build import resolve_spec
from synth import errors
from synth.control.observer import MeasurementModel, high_gain_observer
from synth.errors import InvalidInput
from synth.experiments import (
    Push,
    WalkSettings,
    figures,
    orbit_start_states,
    push_walk,
    velocity_error_walk,
    yaw_coordinate,
)
from synth.gaits.orbit import ORBIT_ATOL, ORBIT_RTOL, load_orbit
from synth.sim.hybrid import simulate
from tests.tolerances import (
    EXPERIMENT_DISTANCE_REDUCTION,
    EXPERIMENT_ESTIMATION_REDUCTION,
    PUSH_IMPULSE_RTOL,
    SKELETON_ATOL,
)

#: Bandwidth of the stable observer (rad/s), as in tests/test_observer.py.
BANDWIDTH = 40.0
#: A bandwidth too slow for the 90 % velocity-estimate error: the walk falls.
SLOW_BANDWIDTH = 8.0
#: Steps of the fast walks.
STEPS = 6
#: A sagittal push (fivelink is planar: world y is its walking direction), N.
PUSH = Push(force=(0.0, 10.0, 0.0), step=2)
#: Peak torque from two samplings (2 ms + the mesh, and the 4 ms trace) of a torque that
#: changes by up to ~1e3 N m/s near the impacts: 1 % of a peak of ~100 N m (measured
#: 3e-14 on fivelink, whose peak is at a step's first instant, which both include).
SAMPLED_PEAK_RTOL = 1e-2
#: The two routes' distances from the orbit after each step (the same DOP853 at the
#: walk's rtol 1e-8; the distances are ~1e-2, the routes' states agree to ~1e-9).
ROUTES_RTOL = 1e-6
#: The trace's compiled COM and base angles against the model's own functions (the same
#: expressions, evaluated compiled and interpreted: measured 0).
TRACE_ATOL = 1e-12
#: Their rate against central differences of step FD_STEP along dq (truncation ~1e-12,
#: round-off ~1e-10 rad/s).
RATE_FD_ATOL, FD_STEP = 1e-7, 1e-6
JSON_KEYS = {"survived", "steps", "final_distance", "final_estimation_error", "failure"}


@pytest.fixture(scope="module")
def fivelink() -> dict[str, Any]:
    model = importlib.import_module("generated.fivelink").model
    orbit = load_orbit(model)
    measurement = MeasurementModel(model.bodies, ("pitch",))
    q0 = orbit.x0[: model.n_q]
    return {
        "model": model,
        "orbit": orbit,
        "observer": high_gain_observer(orbit.controller, measurement, q0, BANDWIDTH),
        "slow": high_gain_observer(orbit.controller, measurement, q0, SLOW_BANDWIDTH),
    }


@pytest.fixture(scope="module")
def walked(fivelink: dict[str, Any]) -> Any:
    f = fivelink
    return velocity_error_walk(f["model"], f["observer"], f["orbit"], steps=STEPS)


def test_velocity_error_walk_converges(fivelink: dict[str, Any], walked: Any) -> None:
    res = walked
    assert res.survived and res.steps == STEPS and res.failure is None
    e, d = res.estimation_errors(), res.distances()
    # The initial error is the 90 % velocity error itself: |0.9 dq*|.
    n_q = fivelink["model"].n_q
    assert_allclose(e[0], 0.9 * np.linalg.norm(fivelink["orbit"].x0[n_q:]), rtol=1e-12)
    assert d[0] == 0.0  # the plant starts on the orbit
    assert e[2] < EXPERIMENT_ESTIMATION_REDUCTION * e[0]
    assert d[-1] < EXPERIMENT_DISTANCE_REDUCTION * d[1]
    assert np.all(np.diff(d[1:]) < 0)  # back towards the orbit at every step
    record = json.loads(json.dumps(res.to_json()))  # plain JSON
    assert JSON_KEYS <= set(record)
    assert record["final_distance"] == pytest.approx(d[-1])
    assert len(record["distance_per_step"]) == STEPS + 1
    assert record["estimation_error_reduction"] == pytest.approx(e[-1] / e[0])


def test_on_orbit_walk_stays_on_orbit(fivelink: dict[str, Any]) -> None:
    """Independent check of the distance: no estimate error, the orbit's own tolerances."""
    f = fivelink
    fine = WalkSettings(rtol=ORBIT_RTOL, atol=ORBIT_ATOL)
    res = velocity_error_walk(
        f["model"], f["observer"], f["orbit"], steps=2, velocity_error=0.0, settings=fine
    )
    assert res.survived and np.max(res.distances()) < 1e-8  # periodicity error ~1e-12


def test_peak_torque_is_the_feedback_at_the_estimate(fivelink: dict[str, Any], walked: Any) -> None:
    """The simulator's sampled max |u| (mesh + every 2 ms) against the feedback evaluated
    at the estimate on the walk's own 4 ms trace: two samplings of one smooth signal."""
    controller, trace = fivelink["observer"].controller, walked.trace
    on_trace = max(
        float(np.max(np.abs(controller.control(trace.domain[k], x_hat))))
        for k, x_hat in zip(trace.step, trace.x_hat, strict=True)
    )
    assert_allclose(walked.physical["peak_torque"], on_trace, rtol=SAMPLED_PEAK_RTOL)


def test_trace_is_the_model_at_its_samples(fivelink: dict[str, Any], walked: Any) -> None:
    """The trace's compiled COM and base angles against the model's own functions: the
    COM by ``model.com`` from the step's stance foot, the angle rate by central
    differences of the angles along ``dq``."""
    model, trace = fivelink["model"], walked.trace
    base = model.bodies.index(model.meta.get("base_body", model.bodies[0]))

    def angles(q: np.ndarray) -> np.ndarray:
        return np.array(model.casadi["body_euler"](q)[base]).ravel()

    n_q, h = model.n_q, FD_STEP
    for i in np.linspace(0, trace.t.size - 1, 9).astype(int):
        x, k = trace.x[i], trace.step[i]
        com = trace.feet[k] + model.com(trace.domain[k], x)[0]
        assert_allclose(trace.com[i], com, rtol=0, atol=TRACE_ATOL)
        q, dq = x[:n_q], x[n_q:]
        assert_allclose(trace.torso_euler[i], angles(q), rtol=0, atol=TRACE_ATOL)
        rate = (angles(q + h * dq) - angles(q - h * dq)) / (2 * h)
        assert_allclose(trace.torso_euler_rate[i], rate, rtol=0, atol=RATE_FD_ATOL)


def test_walk_runs_on_either_route(fivelink: dict[str, Any], walked: Any) -> None:
    """``WalkSettings.integrator``: the scipy route walks the same steps as the default
    (compiled) one; an unknown route is refused."""
    f = fivelink
    reference = velocity_error_walk(
        f["model"], f["observer"], f["orbit"], steps=2, settings=WalkSettings(integrator="scipy")
    )
    assert reference.survived
    assert_allclose(reference.distances(), walked.distances()[:3], rtol=ROUTES_RTOL)
    with pytest.raises(InvalidInput, match="WalkSettings.integrator"):
        WalkSettings(integrator="euler")


def test_fall_is_reported_not_raised(fivelink: dict[str, Any]) -> None:
    f = fivelink
    res = velocity_error_walk(f["model"], f["slow"], f["orbit"], steps=STEPS)
    assert not res.survived and res.failure is not None
    fail = res.failure
    assert fail.step == res.steps + 1 and fail.step <= STEPS
    assert issubclass(getattr(errors, fail.error), errors.HybridSimulationError)
    assert fail.message.startswith("fivelink: domain")
    record = res.to_json()
    assert record["survived"] is False and record["failure"]["error"] == fail.error
    assert record["steps"] == res.steps
    # Independently: one simulate call over the same steps raises that error there.
    n_q = f["model"].n_q
    x0 = f["orbit"].x0
    x_hat0 = x0.copy()
    x_hat0[n_q:] *= 1.9
    cfg = WalkSettings()
    with pytest.raises(getattr(errors, fail.error)) as info:
        simulate(
            f["model"],
            f["slow"],
            f["orbit"].domain,
            np.concatenate([x0, x_hat0]),
            steps=fail.step,
            rtol=cfg.rtol,
            atol=cfg.atol,
            max_step_time=cfg.max_step_time,
        )
    assert info.value.t == pytest.approx(fail.t, abs=1e-9)


def test_push_acts(fivelink: dict[str, Any], walked: Any) -> None:
    f = fivelink
    model = f["model"]
    pushed = push_walk(model, f["observer"], f["orbit"], steps=STEPS, push=PUSH)
    base = walked
    assert pushed.survived and pushed.push_window is not None
    t_on, t_off = pushed.push_window
    T = f["orbit"].step_time
    assert pushed.t_starts[1] < t_on < t_off <= pushed.t_starts[2]
    assert_allclose(t_off - t_on, PUSH.duration * T, rtol=1e-12)
    tp, tb = pushed.trace, base.trace
    # Identical before the window (the same field), different after it.
    before = tp.t < t_on - 0.02
    assert_allclose(tp.x[before], tb.x[: before.sum()], rtol=0, atol=1e-12)
    # Momentum: the extra COM velocity along the force at the window's end ~ F dt / m.
    i, j = int(np.argmin(abs(tp.t - t_off))), int(np.argmin(abs(tb.t - t_off)))
    assert tp.t[i] == pytest.approx(tb.t[j])
    dv = model.com("stance", tp.x[i])[1] - model.com("stance", tb.x[j])[1]
    force = np.asarray(PUSH.force)
    impulse = np.linalg.norm(force) * (t_off - t_on) / model.total_mass
    assert_allclose(dv @ force / np.linalg.norm(force), impulse, rtol=PUSH_IMPULSE_RTOL)
    # Metrics: the deviation after the push exceeds the unpushed walk's, and the steps
    # to recover follow their definition.
    d, d0 = pushed.distances(), base.distances()
    m = pushed.to_json()
    assert m["peak_deviation"] == pytest.approx(np.max(d[PUSH.step :]))
    assert m["peak_deviation"] > 5 * np.max(d0[PUSH.step :])
    s = m["steps_to_recover"]
    thr = m["recovery_distance"]
    assert s is not None
    assert np.all(d[PUSH.step - 1 + s :] <= thr) and d[PUSH.step - 2 + s] > thr


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def test_figures_written(fivelink: dict[str, Any], walked: Any, tmp_path: Path) -> None:
    import matplotlib

    assert matplotlib.get_backend().lower() == "agg"
    model = fivelink["model"]
    spec = resolve_spec("fivelink")
    out = [
        figures.phase_portraits(walked, tmp_path / "phase.png"),
        figures.velocity_estimation_errors(walked, tmp_path / "vel.png", model=model),
        figures.convergence({"walk": walked}, tmp_path / "conv.png", threshold=0.02),
        figures.com_top_view({"walk": walked}, tmp_path / "com.png"),
        figures.stick_strip(model, spec, walked, tmp_path / "stick.png", count=4, steps=2),
        figures.yaw_roll_portraits({"a": walked, "b": walked}, tmp_path / "fig4.png"),
        figures.estimation_errors({"walk": walked}, tmp_path / "fig5.png", model=model),
        figures.full_state_and_modulo_yaw(
            model, spec, {"a": walked, "b": walked}, tmp_path / "fig6.png", count=4, steps=2
        ),
    ]
    sizes = {
        "fig4.png": (13.0, 6.8),  # one row of 3.4 in per walk
        "fig5.png": (13.0, 3.4),
        "fig6.png": (13.0, 8.0),
        "vel.png": (13.0, 4.6),
        "conv.png": (13.0, 4.6),
        "com.png": (13.0, 5.0),
        "phase.png": (6.0, 4.6),
        "stick.png": (13.0, 4.6),
    }
    for path in out:
        assert path.stat().st_size > 10_000
        w, h = sizes[path.name]
        assert _png_size(path) == (round(w * figures.DPI), round(h * figures.DPI))


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_skeleton_reproduces_model_points(name: str) -> None:
    model = importlib.import_module(f"generated.{name}").model
    spec = resolve_spec(name)
    rng = np.random.default_rng(7)
    for domain in model.domains:
        for _ in range(3):
            q = rng.uniform(-0.5, 0.5, model.n_q)
            foot = rng.uniform(-1, 1, 3)
            points, segments = figures.skeleton(model, spec, domain, q, foot)
            ref = model.points(domain, q)
            for p in model.points_names:
                assert_allclose(points[p], ref[p] + foot, rtol=0, atol=SKELETON_ATOL)
            assert segments


def test_biped3d_orbit_starts_and_yaw() -> None:
    """The mirrored domain's start state is where the orbit's own first step lands."""
    model = importlib.import_module("generated.biped3d").model
    orbit = load_orbit(model)
    states = orbit_start_states(model, orbit)
    step = simulate(
        model, orbit.controller, orbit.domain, orbit.x0, rtol=ORBIT_RTOL, atol=ORBIT_ATOL
    )
    assert step.domain != orbit.domain
    assert_allclose(states[step.domain], step.x, rtol=0, atol=1e-9)
    assert yaw_coordinate(model) == model.coordinates.index("qz")
    assert yaw_coordinate(importlib.import_module("generated.fivelink").model) is None


def test_run_reverifies_the_stored_biped3d_design(tmp_path: Path) -> None:
    """`synth run`'s design stage re-checks the stored W on the design's own loop.

    The design chooses its output gains (biped3d's settings: 200 ms settling), so the
    re-verification must linearize at those gains, not at the orbit's.
    """
    from synth.design.results import load_result
    from synth.experiments.pipeline import RunSettings, run_paper

    model = importlib.import_module("generated.biped3d").model
    stored = load_result(model.package_dir / "design.json").controller
    assert stored is not None
    record = run_paper(model, None, RunSettings(out=tmp_path / "run", steps=1, figures=False))
    assert record.controller is not None
    check = record.controller["reverified"]
    assert check["lyapunov_check"], check
    assert check["certified_rate_recomputed"] == pytest.approx(stored.certified_rate, rel=1e-6)
    assert check["reference_relative_difference"] <= 1e-6  # REFERENCE_RTOL
