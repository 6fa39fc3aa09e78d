"""Saved periodic gaits re-verified; a small optimization; options files; the gait file format.

The full biped3d optimization is NOT run here (about a minute or more): it runs from the
command line, ``synth gait biped3d``; its timing is in ``bench/gait.py``.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from synth.errors import SynthError
from synth.gaits.closed_loop import FRICTION
from synth.gaits.gait import Gait, GaitFileError, gait_path, load_gait
from synth.gaits.optimization import guess_start_pose, optimize_gait
from synth.gaits.options import (
    GaitOptions,
    GaitOptionsError,
    builtin_options_path,
    default_options,
    leg_length,
    load_options,
    options_for,
)
from tests.tolerances import CMT_QUADRATURE_RTOL, COARSE_CMT_RTOL, GUESS_POSE_ATOL

GAIT_MODELS = ("fivelink", "biped3d")

#: Re-integration of one collocation interval from its first node (DOP853 at
#: INTEGRATION_RTOL) vs the next node (rad, rad/s). Hermite-Simpson's local error is
#: O(h^5 |d5x/dt5|): ~2e-5 at the 60-interval meshes of the saved gaits (torques with
#: kinks where the CMT switches a joint's power on or off); 2e-4 flags a broken
#: transcription (a wrong defect or interpolant gives >= 1e-2) with margin.
NODE_DEFECT_ATOL = 2e-4
#: The same for the coarse mesh (SMALL_INTERVALS) of the in-suite optimization: the error
#: grows like h^4, (60 / 20)^4 ~ 80 times, to ~2e-3 (measured 2.1e-3); 1e-2 leaves
#: margin, while a wrong transcription gives O(1e-1..1).
SMALL_INTERVALS = 20
COARSE_NODE_DEFECT_ATOL = 1e-2
#: Rate of the re-integrations (the verification specified for the optimizer).
INTEGRATION_RTOL = 1e-10
#: Constraints that IPOPT satisfied to constr_viol_tol = 1e-9 on the scaled NLP; the
#: test recomputes them with the compiled numpy model (linear solve for ddq instead of
#: the collocation's acceleration variables; impact by the explicit KKT solve) and
#: scaling factors up to ~10 separate the two: 1e-6 is round-off plus that margin.
CONSTRAINT_ATOL = 1e-6
#: Periodicity Delta(x(T)) = S_x x(0) of the stored nodes (rad, rad/s): the implicit
#: impact equations hold to ~1e-8 after unscaling; 1e-6 leaves margin.
PERIODICITY_ATOL = 1e-6
#: Average speed L / T vs the target, relative (an equality constraint of the NLP).
SPEED_RTOL = 1e-7
#: The stored re-integration (DOP853 at rtol 1e-10) agrees with an accurate one
#: (VERIFY_REFERENCE_RTOL) to this relative tolerance, or to twice the stored method's own
#: error measured on this machine against the accurate one, whichever is larger: the open-loop
#: instability amplifies the adaptive steps' local errors, so the 1e-10 result depends on
#: the machine's floating point (biped3d: 1.76e-1 stored; 1.753e-1 on another machine,
#: where the rtol 1e-12 value is 1.761e-1).
VERIFY_RTOL = 1e-3
#: Tolerance of the accurate re-integration the stored values are checked against.
VERIFY_REFERENCE_RTOL = 1e-12
#: Upper bound on the open-loop periodicity error (max-abs, rad and rad/s) of the saved
#: gaits: HONEST, not small: node defects ~2e-5 grow by the open-loop instability of
#: these underactuated walkers (e-folding time ~50 ms for biped3d) to ~1e-2..3e-1 over a
#: step; the exact orbit comes from the closed loop. 1.0 catches a non-periodic gait.
OPEN_LOOP_PERIODICITY_MAX = 1.0


def _model(name: str) -> Any:
    return importlib.import_module(f"generated.{name}").model


def _interval_defects(model: Any, gait: Gait) -> np.ndarray:
    domain = gait.domains[0]

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return np.asarray(model.dynamics(domain, x, gait.u_at(t)))

    out = []
    for i in range(gait.n_intervals):
        t0, t1 = gait.t[2 * i], gait.t[2 * i + 2]
        sol = solve_ivp(
            rhs,
            (t0, t1),
            gait.x[2 * i],
            method="DOP853",
            rtol=INTEGRATION_RTOL,
            atol=INTEGRATION_RTOL,
        )
        out.append(np.max(np.abs(sol.y[:, -1] - gait.x[2 * i + 2])))
    return np.array(out)


def check_gait(model: Any, gait: Gait, node_defect_atol: float) -> None:
    """Every constraint of the formulation, recomputed from the stored data."""
    opts = gait.options
    domain = gait.domains[0]
    n_q = model.n_q
    mg = model.total_mass * float(model.meta["gravity"])
    assert gait.model == model.name
    assert gait.model_hash == model.meta["hash"]
    assert gait.x.shape == (len(gait.t), model.n_x)
    assert gait.u.shape == (len(gait.t), model.n_u)
    # dynamics: re-integrated interval by interval
    defects = _interval_defects(model, gait)
    assert defects.max() < node_defect_atol, defects
    # torque and joint bounds
    assert np.all(np.abs(gait.u) <= opts["torque_limit"] + CONSTRAINT_ATOL)
    for i, name in enumerate(model.coordinates):
        lo, hi = opts["q_bounds"][name]
        assert np.all(gait.x[:, i] >= lo - CONSTRAINT_ATOL), name
        assert np.all(gait.x[:, i] <= hi + CONSTRAINT_ATOL), name
    for name in model.coordinates:
        if name.startswith("qK") or name.endswith("K"):  # knees flexed: qK <= 0
            assert np.all(gait.x[:, model.coordinates.index(name)] <= CONSTRAINT_ATOL)
    # guard: swing foot above the ground inside the step, touchdown transversal
    guards = np.array([model.guard(domain, x) for x in gait.x])
    assert np.all(guards[1:-1, 0] > 0.0)
    assert abs(guards[-1, 0]) < CONSTRAINT_ATOL
    assert guards[-1, 1] <= opts["touchdown_rate"] + CONSTRAINT_ATOL
    s = gait.t[1:-1] / gait.step_time
    assert np.all(guards[1:-1, 0] >= opts["clearance"] * (4 * s * (1 - s)) ** 2 - 1e-9)
    # ground reaction: unilateral, inside the friction cone (mu of the options); the
    # design mu stays below the ground's, which the exact orbit is checked against
    assert opts["mu"] < FRICTION
    grf = np.array([model.grf(domain, x, u) for x, u in zip(gait.x, gait.u, strict=True)])
    assert np.all(grf[:, 2] >= opts["grf_margin"] * mg - CONSTRAINT_ATOL * mg)
    tangential = np.hypot(grf[:, 0], grf[:, 1])
    assert np.all(tangential <= opts["mu"] * grf[:, 2] + CONSTRAINT_ATOL * mg)
    # impact: periodic, compressive impulse in the cone, old stance foot lifts off
    x_plus, impulse = model.impact(domain, gait.xT)
    np.testing.assert_allclose(x_plus, gait.symmetry @ gait.x0, rtol=0, atol=PERIODICITY_ATOL)
    assert impulse[-1] >= opts["impulse_min"] - CONSTRAINT_ATOL
    assert np.linalg.norm(impulse[:-1]) <= opts["mu"] * impulse[-1] + CONSTRAINT_ATOL
    _, sigma_next = model.guard(model.next_domain(domain), x_plus)
    assert sigma_next >= opts["liftoff_rate"] - CONSTRAINT_ATOL
    # speed and step length (swing foot y at touchdown)
    swing = {d["name"]: d for d in model.meta["domains"]}[domain]["swing"]
    length = model.points(domain, gait.xT[:n_q])[swing][1]
    assert gait.step_length == pytest.approx(length, rel=1e-9)
    assert gait.speed == pytest.approx(opts["speed"], rel=SPEED_RTOL)
    assert gait.speed == pytest.approx(gait.step_length / gait.step_time, rel=1e-12)
    # phasing variable strictly decreasing along the grid
    tau = np.array([model.phase(domain, x[:n_q]) for x in gait.x])
    assert np.all(np.diff(tau) < 0), np.diff(tau)
    # CMT recomputed by Simpson's rule on the grid
    power = np.abs(gait.u * (gait.x[:, n_q:] @ model.B)).sum(axis=1)
    w = np.ones(len(gait.t))
    w[1::2], w[2:-1:2] = 4.0, 2.0
    work = float(w @ power) * gait.step_time / (6.0 * gait.n_intervals)
    assert gait.cmt == pytest.approx(work / (mg * gait.step_length), rel=1e-6, abs=1e-9)


# ---------------------------------------------------------------------- saved gaits
@pytest.fixture(scope="module", params=GAIT_MODELS)
def saved(request: pytest.FixtureRequest) -> tuple[Any, Gait]:
    model = _model(str(request.param))
    return model, load_gait(model)  # checks the model hash


def test_saved_gait_satisfies_constraints(saved: tuple[Any, Gait]) -> None:
    model, gait = saved
    check_gait(model, gait, NODE_DEFECT_ATOL)
    assert gait.domains == (["R", "L"] if model.name == "biped3d" else ["stance"])
    # the stored gait was optimized with the settings of the model's options file
    options = options_for(model)
    assert gait.speed == pytest.approx(options.speed, rel=SPEED_RTOL)
    assert gait.options["torque_limit"] == options.torque_limit
    assert gait.options["q_bounds"] == {n: [lo, hi] for n, lo, hi in options.q_bounds}
    assert gait.n_intervals == options.n_intervals
    # the solver record is consistent: both phases converged, iterations add up
    phases = gait.solver["phases"]
    assert [p["name"] for p in phases] == ["effort", "cmt"]
    assert all(p["status"] == "Solve_Succeeded" for p in phases)
    assert gait.solver["iterations"] == sum(p["iterations"] for p in phases)
    assert gait.solver["constraint_violation"] < 1e-8


def test_saved_gait_symmetry(saved: tuple[Any, Gait]) -> None:
    model, gait = saved
    S = np.eye(model.n_q) if model.name == "fivelink" else model.symmetry
    np.testing.assert_array_equal(gait.symmetry, np.kron(np.eye(2), S))


def test_saved_gait_reintegration_is_reproducible(saved: tuple[Any, Gait]) -> None:
    from synth.gaits.optimization import verify_gait

    model, gait = saved
    stored = gait.verification
    v = verify_gait(model, gait, rtol=stored["rtol"], atol=stored["atol"])
    tight = VERIFY_REFERENCE_RTOL
    ref = verify_gait(model, gait, rtol=tight, atol=tight)
    for key in ("periodicity_error", "final_state_error", "cmt_integrated"):
        method_error = abs(v[key] - ref[key])  # the stored method's error, measured here
        tol = max(2.0 * method_error, VERIFY_RTOL * abs(ref[key]), 1e-9)
        assert abs(stored[key] - ref[key]) <= tol, (key, stored[key], ref[key], v[key])
    assert v["periodicity_error"] < OPEN_LOOP_PERIODICITY_MAX
    # the CMT re-integrated interval by interval is close to the collocation's quadrature
    # (the whole-step re-integration drifts off the open-loop-unstable orbit)
    assert v["cmt_piecewise"] == pytest.approx(gait.cmt, rel=CMT_QUADRATURE_RTOL)


def test_saved_gait_file_is_deterministic(saved: tuple[Any, Gait], tmp_path: Path) -> None:
    model, gait = saved
    out = gait.save(tmp_path / "gait.json")
    assert out.read_text() == gait_path(model).read_text()
    again = Gait.load(out, model_hash=model.meta["hash"])
    np.testing.assert_array_equal(again.x, gait.x)
    np.testing.assert_array_equal(again.u, gait.u)
    assert list(json.loads(out.read_text())) == list(gait.to_dict())


# ---------------------------------------------------------------------- small optimization
def test_small_fivelink_optimization_converges() -> None:
    model = _model("fivelink")
    gait = optimize_gait(model, n_intervals=SMALL_INTERVALS, print_every=1000)
    assert gait.solver["status"] == "Solve_Succeeded"
    assert gait.solver["constraint_violation"] < 1e-8
    check_gait(model, gait, COARSE_NODE_DEFECT_ATOL)
    # the coarse optimum is near the stored 60-interval one (an independent solve)
    assert gait.cmt == pytest.approx(load_gait(model).cmt, rel=COARSE_CMT_RTOL)
    assert gait.options["source"] == str(builtin_options_path("fivelink"))


# ---------------------------------------------------------------------- file format
@pytest.fixture(scope="module")
def good_file(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    model = _model("fivelink")
    data: dict[str, Any] = json.loads(gait_path(model).read_text())
    return data


def _write(tmp_path: Path, data: Any) -> Path:
    path = tmp_path / "bad_gait.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _assert_one_line(exc: pytest.ExceptionInfo[GaitFileError], path: Path, field: str) -> None:
    msg = str(exc.value)
    assert "\n" not in msg
    assert str(path) in msg
    assert field in msg
    assert isinstance(exc.value, ValueError)


@pytest.mark.parametrize(
    ("field", "mutate"),
    [
        ("x", lambda d: d.__setitem__("x", d["x"][:-1])),
        ("u", lambda d: d.__setitem__("u", [row[:2] for row in d["u"]][:-2])),
        ("t", lambda d: d.__setitem__("t", list(reversed(d["t"])))),
        ("step_time", lambda d: d.__setitem__("step_time", "fast")),
        ("symmetry", lambda d: d.__setitem__("symmetry", [[1.0]])),
        ("speed", lambda d: d.__setitem__("speed", 2 * d["speed"])),
        ("model_hash", lambda d: d.pop("model_hash")),
        ("x", lambda d: d["x"][3].__setitem__(0, None)),
        ("domains", lambda d: d.__setitem__("domains", [])),
        ("domains[1]", lambda d: d.__setitem__("domains", ["stance", ""])),
        ("step_time: must be > 0", lambda d: d.__setitem__("step_time", -0.4)),
        ("cmt: must be a finite number", lambda d: d.__setitem__("cmt", float("nan"))),
        ("interpolation", lambda d: d.__setitem__("interpolation", "linear")),
        ("format: format 2 is not 1", lambda d: d.__setitem__("format", 2)),
        ("options: must be a JSON object", lambda d: d.__setitem__("options", [])),
        ("extra: unknown field", lambda d: d.__setitem__("extra", 1)),
    ],
)
def test_malformed_gait_file(
    tmp_path: Path, good_file: dict[str, Any], field: str, mutate: Any
) -> None:
    data = json.loads(json.dumps(good_file))
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(GaitFileError) as exc:
        Gait.load(path)
    _assert_one_line(exc, path, field)


def test_invalid_json(tmp_path: Path) -> None:
    path = _write(tmp_path, '{"format": 1, "model": ')
    with pytest.raises(GaitFileError) as exc:
        Gait.load(path)
    _assert_one_line(exc, path, "json")


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.json"
    with pytest.raises(GaitFileError) as exc:
        Gait.load(path)
    _assert_one_line(exc, path, "file")


def test_hash_mismatch(tmp_path: Path, good_file: dict[str, Any]) -> None:
    path = _write(tmp_path, good_file)
    Gait.load(path)  # fine without a hash check
    with pytest.raises(GaitFileError) as exc:
        Gait.load(path, model_hash="0" * 64)
    _assert_one_line(exc, path, "model_hash")


# ---------------------------------------------------------------------- options
def _options_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.gait.toml"
    path.write_text(text)
    return path


def test_a_gait_stored_before_an_option_existed_is_current_at_its_default() -> None:
    # fivelink's stored gait predates scuff_window: made at its default (None, clearance
    # everywhere), it is not stale, and `synth run fivelink` uses it as stored
    import dataclasses

    from synth.gaits.gait import stored_gait

    model = importlib.import_module("generated.fivelink").model
    gait = load_gait(model)
    options = options_for(model, None, None)
    assert "scuff_window" not in gait.options and options.scuff_window is None
    assert stored_gait(model, options) is not None
    # set away from its default, the missing option makes the stored gait stale
    moved = dataclasses.replace(options, scuff_window=(0.3, 0.7))
    assert stored_gait(model, moved) is None
    assert stored_gait(model, dataclasses.replace(options, speed=options.speed + 0.1)) is None


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[gait]\nspeed = -1.0\n", "gait.speed"),
        ("[gait]\nspeed = 'fast'\n", "gait.speed"),
        ("[gait]\nstep_time_bounds = [1.0, 0.5]\n", "gait.step_time_bounds"),
        ("[gait]\nn_intervals = 1.5\n", "gait.n_intervals"),
        ("[gait]\nsped = 0.5\n", "gait.sped"),
        ("[gait.q_bounds]\nqX = [-1.0, 1.0]\n", "gait.q_bounds.qX"),
        ("[gait.q_bounds]\nqT = [1.0, -1.0]\n", "gait.q_bounds.qT"),
        ("[gait.guess]\nbump_joint = 'knee'\n", "gait.guess.bump_joint"),
        ("[gait]\nscuff_window = [0.7, 0.2]\n", "gait.scuff_window"),
        ("[gait]\nhessian = 'bfgs'\n", "gait.hessian"),
        ("[gait\n", "<toml>"),
        ("[other]\nspeed = 1.0\n", "other"),
    ],
)
def test_malformed_options_file(tmp_path: Path, text: str, field: str) -> None:
    model = _model("fivelink")
    path = _options_file(tmp_path, text)
    with pytest.raises(GaitOptionsError) as exc:
        load_options(path, model)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path.absolute()}: {field}: "), msg
    assert isinstance(exc.value, SynthError)


def test_options_file_overrides_defaults(tmp_path: Path) -> None:
    model = _model("fivelink")
    path = _options_file(tmp_path, "[gait]\nspeed = 0.65\n[gait.q_bounds]\nqT = [-0.3, 0.2]\n")
    options = load_options(path, model)
    defaults = default_options(model)
    assert options.speed == 0.65
    lo, hi = options.bounds(model.coordinates)
    assert (lo[0], hi[0]) == (-0.3, 0.2)
    np.testing.assert_array_equal(lo[1:], defaults.bounds(model.coordinates)[0][1:])
    assert options.replace(speed=0.7).speed == 0.7
    with pytest.raises(GaitOptionsError, match=r"gait\.n_intervals: must be >= 2"):
        options.replace(n_intervals=1)
    with pytest.raises(GaitOptionsError, match=r"gait\.color: unknown option"):
        options.replace(color="red")


def test_default_options_from_the_model() -> None:
    """Defaults follow from the leg geometry and mass (fivelink: legs 0.8 m, 32 kg)."""
    model = _model("fivelink")
    length = leg_length(model)
    assert length == pytest.approx(0.8, abs=1e-12)  # femur 0.4 m + tibia 0.4 m
    options = default_options(model)
    g = float(model.meta["gravity"])
    assert options.speed == pytest.approx(np.sqrt(0.05 * g * length), abs=1e-3)
    assert options.torque_limit == pytest.approx(0.5 * model.total_mass * g * length, abs=0.05)
    assert isinstance(options, GaitOptions)


def test_guess_pose_from_leg_geometry(tmp_path: Path) -> None:
    """The swing foot lands L behind (checked with the model's kinematics), and the pose
    is no farther from q = 0 than the closed-form straight-kneed one (legs at
    +-asin(L / 2 l), torso upright), which also satisfies the conditions."""
    model = _model("fivelink")
    step = 0.3
    q = guess_start_pose(model, step)
    pts = model.points(model.domains[0], q)
    assert pts["foot2"][2] == pytest.approx(0.0, abs=GUESS_POSE_ATOL)
    assert pts["foot2"][1] == pytest.approx(-step, abs=GUESS_POSE_ATOL)
    # the minimum-norm pose bends the knees too; its cost is at most the straight pose's
    alpha = np.arcsin(step / 2 / leg_length(model))
    straight = np.array([0.0, alpha, 0.0, -alpha, 0.0])
    assert float(q @ q) <= float(straight @ straight) + GUESS_POSE_ATOL


def test_passive_model_has_no_gait() -> None:
    with pytest.raises(GaitOptionsError, match=r"compass has no actuators"):
        optimize_gait(_model("compass"))


def test_cli_unknown_model() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "synth.cli", "gait", "no_such_robot"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no_such_robot" in lines[0], proc.stderr
