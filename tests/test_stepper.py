"""The compiled route of the hybrid simulator (synth.sim.stepper) against the scipy route.

Both routes run the same DOP853 with the same step-size control, so with the same
tolerances they take the same steps up to round-off (the initial step's difference
quotient and the step-size factors amplify round-off to ~1e-8 relative in the mesh).
Impacts, domain switching and the physical checks are the same code. Compared on the
passive compass, fivelink and biped3d (controller, and controller + observer).
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import simpson, solve_ivp

# scipy's DOP853 tableau and dense output: the reference of the compiled stepper's own
from scipy.integrate._ivp import dop853_coefficients as dop853
from scipy.integrate._ivp.rk import Dop853DenseOutput
from scipy.optimize import brentq

from modelgen.compiler import LibrarySource, cached_libraries, cached_library
from modelgen.errors import BuildError
from synth.control.observer import IMU_BODIES, MeasurementModel, high_gain_observer
from synth.control.virtual_constraints import (
    DecouplingSingular,
    VirtualConstraintController,
    chebyshev_series_function,
)
from synth.errors import ContactInfeasible, GuardNotReached
from synth.gaits.orbit import load_orbit
from synth.sim.batch import simulate_batch
from synth.sim.disturbance import Disturbance, point_jacobian
from synth.sim.hybrid import simulate
from synth.sim.loops import loop_definition
from synth.sim.records import Simulation
from synth.sim.stepper import CAPACITY, EVENT, compiled_loop, loop_library

# ---------------------------------------------------------------- tolerances (why)
#: Integrator tolerance of the comparisons (rtol = atol).
TOL = 1e-12
#: Impact times of the two routes (issue target): each is located to 1e-13 s on its own
#: dense output; the outputs differ by the integration error, ~1e-12 at TOL.
IMPACT_TIME_ATOL = 1e-10
#: States at the impacts, relative to max(1, |x|): a few steps of integration error at
#: TOL, amplified by the closed loop's growth over a step (measured <= 2e-12).
STATE_RTOL = 1e-9
#: Stance-foot force and torque statistics (N, N m) are extremes over *sampled* times,
#: which include each route's own mesh: they differ by the variation between nearby
#: samples (measured up to 6e-4 N on biped3d, whose normal force is ~300 N): 1e-5 relative.
FORCE_RTOL = 1e-5
#: Friction ratio over the same samples.
RATIO_ATOL = 1e-6
#: Mid-step clearance (m): the exact local minima inside the window or the exact
#: heights at its edges, so only the routes' state difference (STATE_RTOL) enters
#: (measured 1.7e-12 m on biped3d at 1e-10; the sampled minimum it replaced differed by
#: 3.2e-5 m on fivelink once the routes' meshes parted by a step).
CLEARANCE_ATOL = 1e-9
#: Two evaluation orders of the same sums (dense output, guard): a few ulps.
ROUND_OFF = 1e-13
#: Dense-output coefficients of one step, C against scipy's formulas in numpy, relative
#: to the terms they sum (h |D| |K|: the higher ones cancel to ~1e-9 of that): the two
#: fields (SX with LDLᵀ, MX with QR) agree to round-off (measured 1.2e-16 over 50
#: compass steps).
DENSE_RTOL = 1e-13
#: Two inverses of the same decoupling matrix by LU with partial pivoting (C, LAPACK):
#: relative differences of |D^-1|_1 up to ~cond(D) eps, cond(D) <= 300 on the biped3d
#: stride of the test: 7e-14 (measured 2.8e-15).
RCOND_RTOL = 1e-13
#: The C phase curve against the SX series, relative to each quantity's largest value:
#: the derivative coefficients by one product instead of the basis' derivative
#: recurrences, the basis four terms at a time and the sums in two halves, ~K eps
#: (measured 1.8e-14 on biped3d, K = 63).
SERIES_RTOL = 1e-13
#: Relative tolerance of the event roots (brentq's default, 4 EPS).
ROOT_RTOL = 4 * float(np.finfo(float).eps)
#: Work-energy balance over a push window (as tests/test_disturbance.py): the dense
#: output at TOL and Simpson's rule on 2001 samples, ~1e-12 of the work.
WORK_RTOL = 1e-8
#: Ground reaction against m a_com - m g - F with a_com by central differences of the
#: dense output (h = 1e-5 s): ~1e-7 relative of forces ~200 N.
NEWTON_RTOL = 1e-5

SLOPE = math.radians(3.0)
COMPASS_GAIT = np.array([0.271028680499, -0.542057360998, -1.092383589884, 0.715009640976])


def _model(name: str) -> Any:
    return importlib.import_module(f"generated.{name}").model


def _compare(a: Simulation, b: Simulation) -> None:
    assert len(a.steps) == len(b.steps)
    for ra, rb in zip(a.steps, b.steps, strict=True):
        assert ra.domain == rb.domain and ra.next_domain == rb.next_domain
        assert abs(ra.t_impact - rb.t_impact) < IMPACT_TIME_ATOL
        scale = max(1.0, float(np.abs(ra.x_minus).max()))
        assert_allclose(rb.x_minus, ra.x_minus, rtol=0, atol=STATE_RTOL * scale)
        assert_allclose(rb.x_plus, ra.x_plus, rtol=0, atol=STATE_RTOL * scale)
        assert_allclose(rb.min_normal_force, ra.min_normal_force, rtol=FORCE_RTOL)
        assert abs(rb.max_friction_ratio - ra.max_friction_ratio) < RATIO_ATOL
        assert_allclose(rb.max_torque, ra.max_torque, rtol=FORCE_RTOL)
        assert abs(rb.min_clearance - ra.min_clearance) < CLEARANCE_ATOL
        assert len(ra.ground_crossings) == len(rb.ground_crossings)
        assert_allclose(rb.ground_crossings, ra.ground_crossings, rtol=0, atol=IMPACT_TIME_ATOL)
        t = np.linspace(ra.t_start, ra.t_impact, 23)
        assert_allclose(rb.trajectory(t), ra.trajectory(t), rtol=0, atol=STATE_RTOL * scale)


def _both(model: Any, feedback: Any, domain: str, x0: np.ndarray, **kw: Any) -> None:
    a = simulate(model, feedback, domain, x0, integrator="scipy", rtol=TOL, atol=TOL, **kw)
    b = simulate(model, feedback, domain, x0, integrator="compiled", rtol=TOL, atol=TOL, **kw)
    _compare(a, b)


def test_long_segment_takes_scipys_steps_across_buffer_refills() -> None:
    """1501 steps (the C buffer holds CAPACITY = 512): the same steps as solve_ivp."""
    model = _model("compass")
    loop = compiled_loop(model, None, "stance")
    assert loop is not None
    seg = loop.integrate(
        0.0, COMPASS_GAIT, 3.0, rtol=TOL, atol=TOL, max_step=0.002, mode=1, lift=np.inf
    )  # lift = inf: no event
    ref = solve_ivp(
        lambda _t, x: model.dynamics("stance", x), (0.0, 3.0), COMPASS_GAIT,
        method="DOP853", rtol=TOL, atol=TOL, max_step=0.002,
    )  # fmt: skip
    assert seg.steps is not None and seg.steps.starts.size > 2 * CAPACITY
    assert seg.steps.starts.size == ref.t.size - 1
    assert_allclose(seg.steps.starts, ref.t[:-1], rtol=0, atol=IMPACT_TIME_ATOL)
    assert_allclose(seg.y, ref.y[:, -1], rtol=0, atol=STATE_RTOL)


def _scipy_dense_coefficients(
    f: Any, t_old: float, t_new: float, y_old: np.ndarray, stages: np.ndarray
) -> np.ndarray:
    """scipy's ``DOP853._dense_output_impl`` in numpy: the three extra stages of field
    ``f`` and the coefficients ``F`` ``(7, n)`` of one step from its 13 stages."""
    h = t_new - t_old
    K = np.zeros((dop853.N_STAGES_EXTENDED, y_old.size))
    K[: dop853.N_STAGES + 1] = stages
    for s in range(dop853.N_STAGES + 1, dop853.N_STAGES_EXTENDED):
        K[s] = f(y_old + K[:s].T @ dop853.A[s, :s] * h)
    delta = h * (K[: dop853.N_STAGES].T @ dop853.B)
    F = np.empty((dop853.INTERPOLATOR_POWER, y_old.size))
    F[0] = delta
    F[1] = h * K[0] - delta
    F[2] = 2 * delta - h * (K[dop853.N_STAGES] + K[0])
    F[3:] = h * dop853.D @ K
    return F


def test_dense_output_is_computed_on_demand_as_scipy_computes_it() -> None:
    """A step's coefficients, computed when it is first evaluated inside (hz_dense),
    against scipy's dense-output formulas in numpy on the same stages with the model's own
    field; the states at the mesh need none: the stored ones."""
    model = _model("compass")
    loop = compiled_loop(model, None, "stance")
    assert loop is not None
    seg = loop.integrate(
        0.0, COMPASS_GAIT, 0.5, rtol=TOL, atol=TOL, max_step=0.01, mode=1, lift=np.inf
    )
    steps = seg.steps
    assert steps is not None and steps.starts.size > 20
    k = steps.starts.size
    assert_array_equal(steps(steps.starts[0]), steps.y_old[0])
    ends = steps(steps.ends).T  # each at x = 1 of its own step: y_old + (y_new - y_old)
    expected = np.vstack([steps.y_old[1:], seg.y])
    assert_allclose(ends, expected, rtol=0, atol=ROUND_OFF * np.abs(expected).max())
    chosen = np.array([0, k // 2, k - 1])
    F = steps.coefficients(chosen)
    for j, Fj in zip(chosen, F, strict=True):
        reference = _scipy_dense_coefficients(
            lambda y: model.dynamics("stance", y),
            steps.starts[j], steps.ends[j], steps.y_old[j], steps.stages[j],
        )  # fmt: skip
        # the size of the terms the coefficients sum: h |D| |K|
        h = steps.ends[j] - steps.starts[j]
        terms = h * np.abs(dop853.D).sum(axis=1).max() * np.abs(steps.stages[j]).max()
        assert_allclose(Fj, reference, rtol=0, atol=DENSE_RTOL * terms)
    middle = 0.5 * (steps.starts[chosen] + steps.ends[chosen])
    inside = steps(middle)  # the coefficients just computed, by Horner
    for c, j in enumerate(chosen):
        scipy_step = Dop853DenseOutput(steps.starts[j], steps.ends[j], steps.y_old[j], F[c])
        assert_allclose(inside[:, c], scipy_step(middle[c]), rtol=0, atol=ROUND_OFF)


def test_compass_passive_gait_routes_agree() -> None:
    """Three passive steps: includes the mid-stance scuff crossings and the lift-offs."""
    _both(_model("compass"), None, "stance", COMPASS_GAIT, steps=3)


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_closed_loop_routes_agree(name: str) -> None:
    model = _model(name)
    orbit = load_orbit(model)
    x0 = orbit.x0.copy()
    x0[model.n_q :] *= 1.02  # off the orbit: the outputs are not zero
    _both(model, orbit.controller, orbit.domain, x0, steps=2)


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_observer_routes_agree(name: str) -> None:
    model = _model(name)
    orbit = load_orbit(model)
    measurement = MeasurementModel(IMU_BODIES if name == "biped3d" else model.bodies)
    observer = high_gain_observer(orbit.controller, measurement, orbit.x0[: model.n_q], 40.0)
    x_hat = orbit.x0.copy()
    x_hat[model.n_q :] *= 1.1
    _both(model, observer, orbit.domain, np.concatenate([orbit.x0, x_hat]), steps=2)


def _observer_segment(t_end: float) -> tuple[Any, Any, Any, Any, np.ndarray]:
    """``(model, orbit, loop, segment, z0)``: biped3d's observer loop (40 rad/s) from the
    orbit's start with a 1 % estimate error, integrated to ``t_end`` s without events."""
    model = _model("biped3d")
    orbit = load_orbit(model)
    observer = high_gain_observer(
        orbit.controller, MeasurementModel(IMU_BODIES), orbit.x0[: model.n_q], 40.0
    )
    loop = compiled_loop(model, observer, orbit.domain)
    assert loop is not None
    z0 = np.concatenate([orbit.x0, orbit.x0 * 1.01])
    seg = loop.integrate(
        0.0, z0, t_end, rtol=TOL, atol=TOL, max_step=0.01, mode=1, lift=np.inf
    )  # lift = inf: no event
    return model, orbit, loop, seg, z0


def test_mesh_probe_rows_are_the_probe_at_the_integrators_states() -> None:
    """The rows hz_integrate evaluates with the field at each step's end are the probe's
    at the stored states, to the bit, across buffer refills (compass, 1501 steps) and with
    decoupling matrices (biped3d's observer loop); the contact samples use them at the
    mesh and probe the dense output elsewhere."""
    compass = compiled_loop(_model("compass"), None, "stance")
    assert compass is not None
    long = compass.integrate(
        0.0, COMPASS_GAIT, 3.0, rtol=TOL, atol=TOL, max_step=0.002, mode=1, lift=np.inf
    )
    _model_, _orbit, observer, short, _z0 = _observer_segment(0.4)
    for loop, seg in ((compass, long), (observer, short)):
        steps = seg.steps
        assert steps is not None
        states = np.vstack([steps.y_old, steps.y_end])
        rcond = np.empty(len(states))
        with_decoupling = loop.definition.n_torque > 0
        assert_array_equal(
            steps.probes, loop.probe(states, rcond=rcond if with_decoupling else None)
        )
        if with_decoupling:
            assert_array_equal(steps.rcond, rcond)
        k = steps.starts.size
        middles = 0.5 * (steps.starts + steps.ends)
        times = np.sort(np.concatenate([steps.starts, middles, [steps.t_max]]))
        rows = steps.probe_rows(times)
        mesh = np.isin(times, steps.ts)
        assert_array_equal(rows[mesh], np.arange(k + 1))
        assert np.all(rows[~mesh] == -1)
        Z = steps(times).T
        Z[mesh] = states  # the integrator's own states, not the dense output's rounding
        for ours, reference in zip(
            loop.contact_samples_on(steps, times), loop.contact_samples(Z), strict=True
        ):
            if reference is None:
                assert ours is None
            else:
                assert_array_equal(ours, reference)
        # an event root ends the segment inside its last step: no row at the step's end
        steps.ts[-1] = middles[-1]
        assert_array_equal(steps.probe_rows(np.array([steps.ts[-2], steps.t_max])), [k - 1, -1])


def test_scalar_dense_output_and_loop_guard_agree_with_their_references() -> None:
    """The event root finders' fast paths: one state of the dense output (expanded
    Horner weights) against the array path, and the loop library's guard against
    ``model.guard``, on an observer segment of biped3d (36 states)."""
    model, orbit, loop, seg, z0 = _observer_segment(0.2)
    assert seg.steps is not None
    times = np.linspace(0.0, seg.steps.t_max, 23)
    array = seg.steps(times)
    for k, t in enumerate(times):
        z = seg.steps(float(t))
        assert_allclose(z, array[:, k], rtol=0, atol=ROUND_OFF * np.abs(array).max())
        assert_allclose(
            loop.guard(z), model.guard(orbit.domain, z[: model.n_x]), rtol=0, atol=ROUND_OFF
        )
    with pytest.raises(ValueError, match="guard needs a state"):
        loop.guard(z0[: model.n_x])


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_phase_curve_in_c_is_the_sx_series(name: str) -> None:
    """The stepper's C phase curve (series block, vector loop) against
    ``chebyshev_series_function`` of H C_q: on the range, in its margins and beyond
    them (the tangent continuation, d2q*/dtau2 = 0), n_u 4 (fivelink) and 6 (biped3d,
    rows padded to 8)."""
    model = _model(name)
    orbit = load_orbit(model)
    ctl = orbit.controller
    loop = compiled_loop(model, ctl, orbit.domain)
    assert loop is not None
    curve = ctl.curves[orbit.domain]
    m, K = model.n_u, curve.coefficients.shape[1]
    H = np.reshape(ctl.xi[orbit.domain], (m, model.n_q), order="F")
    C = (H @ curve.coefficients).ravel(order="F")
    series = chebyshev_series_function(m, K)
    lo, hi = sorted((curve.tau_start, curve.tau_end))
    width = hi - lo
    edges = [lo, hi, lo - 1e-3 * width, hi + 1e-3 * width]
    taus = np.concatenate([np.linspace(lo - 0.02 * width, hi + 0.02 * width, 401), edges])
    ours = np.array([loop.phase_curve(t) for t in taus])
    reference = np.array(
        [[v.full().ravel() for v in series(t, C, [curve.tau_start, curve.tau_end])] for t in taus]
    )
    for j in range(3):  # q*, q*', q*'' each against its own size
        scale = np.abs(reference[:, j]).max()
        assert_allclose(ours[:, j], reference[:, j], rtol=0, atol=SERIES_RTOL * scale)
    beyond = (taus < lo - 1e-3 * width) | (taus > hi + 1e-3 * width)
    assert beyond.any() and np.all(ours[beyond, 2] == 0.0)
    with pytest.raises(ValueError, match="no phase curve"):
        compiled_loop(model, None, orbit.domain).phase_curve(lo)  # type: ignore[union-attr]


def test_event_roots_in_c_agree_with_brentq() -> None:
    """The C event function and Brent's method against the loop's guard on the dense
    output and ``scipy.optimize.brentq``, on the step of biped3d where the swing foot
    rises through 1 mm; and their errors."""
    model = _model("biped3d")
    orbit = load_orbit(model)
    loop = compiled_loop(model, orbit.controller, orbit.domain)
    assert loop is not None
    lift = 1e-3
    seg = loop.integrate(0.0, orbit.x0, 0.5, rtol=TOL, atol=TOL, max_step=0.01, mode=1, lift=lift)
    assert seg.status == EVENT and seg.steps is not None
    last = seg.steps.last_step()
    a, b = last.t_min, last.t_max

    def height(t: float) -> float:
        return loop.guard(last(t))[0] - lift

    for t in np.linspace(a, b, 7):
        assert_allclose(loop.event_value(last, 0, lift, t), height(t), rtol=0, atol=ROUND_OFF)
        rate = loop.guard(last(t))[1]
        assert_allclose(loop.event_value(last, 1, 0.0, t), rate, rtol=0, atol=ROUND_OFF)
    for xtol in (1e-13, 1e-6):
        ours = loop.event_root(last, 0, lift, a, b, xtol=xtol, rtol=ROOT_RTOL, maxiter=100)
        theirs = brentq(height, a, b, xtol=xtol, rtol=ROOT_RTOL)
        # both meet brentq's test: each within xtol + rtol t of the sign change
        width = xtol + ROOT_RTOL * abs(b)
        assert abs(ours - theirs) <= 2 * width
        assert height(ours - width) < 0.0 < height(ours + width)
    with pytest.raises(ValueError, match="different signs"):
        loop.event_root(last, 0, lift, a, a + 0.5 * (b - a) * 1e-9, xtol=1e-13, rtol=0.0, maxiter=9)
    with pytest.raises(RuntimeError, match="no convergence in 1 iterations"):
        loop.event_root(last, 0, lift, a, b, xtol=1e-13, rtol=ROOT_RTOL, maxiter=1)
    with pytest.raises(ValueError, match="one step"):
        loop.event_value(seg.steps, 0, lift, a)


def test_compass_push_routes_agree() -> None:
    """A push on the hip during part of the second step: split at its switches, both routes."""
    push = Disturbance(force=(0.0, 6.0, -2.0), t_start=0.9, t_end=1.1, point="hip")
    _both(_model("compass"), None, "stance", COMPASS_GAIT, steps=3, disturbances=[push])


def test_observer_push_routes_agree() -> None:
    """A frontal push on the COM (world x; 20 N: 70 N is the paper's on its designed
    controller, xi0's walk cannot take it in its first step) during a biped3d step."""
    model = _model("biped3d")
    orbit = load_orbit(model)
    observer = high_gain_observer(
        orbit.controller, MeasurementModel(IMU_BODIES), orbit.x0[: model.n_q], 40.0
    )
    T = orbit.step_time
    push = Disturbance(force=(20.0, 0.0, 0.0), t_start=0.3 * T, t_end=0.5 * T)
    z0 = np.concatenate([orbit.x0, orbit.x0])
    _both(model, observer, orbit.domain, z0, steps=1, disturbances=[push])


def test_push_work_equals_energy_change_on_the_compiled_route() -> None:
    """d(T + V)/dt = F . v_point inside the window: the compiled field's push term."""
    model = _model("compass")
    push = Disturbance(force=(0.0, 8.0, -3.0), t_start=0.05, t_end=0.25, point="hip")
    sim = simulate(
        model, None, "stance", COMPASS_GAIT, integrator="compiled", rtol=TOL, atol=TOL,
        disturbances=[push],
    )  # fmt: skip
    rec = sim.steps[0]
    t = np.linspace(push.t_start, push.t_end, 2001)
    X = rec.trajectory(t).T
    energy = np.array([sum(model.energy("stance", x)) for x in X])
    J = point_jacobian(model, "stance", push.point)
    power = [np.asarray(push.force) @ (np.asarray(J(x[:2])) @ x[2:]) for x in X]
    work = simpson(power, x=t)
    assert abs(work) > 0.1  # the push did real work (J)
    assert energy[-1] - energy[0] == pytest.approx(work, rel=WORK_RTOL)


def test_pushed_ground_reaction_obeys_newtons_law() -> None:
    """Under a push F the stance foot carries m a_com - m g - F, on both routes.

    a_com is a central difference of the COM velocity on the pushed trajectory (h =
    1e-5 s: truncation ~h^2 |jerk| and round-off ~eps |v| / h, both below 1e-6 of m g).
    """
    model = _model("compass")
    push = Disturbance(force=(0.0, 8.0, -3.0), t_start=0.05, t_end=0.25, point="hip")
    loop = compiled_loop(model, None, "stance", push_points=("hip",))
    assert loop is not None
    forces = np.asarray(push.force)
    for integrator in ("compiled", "scipy"):
        sim = simulate(
            model, None, "stance", COMPASS_GAIT, integrator=integrator, rtol=TOL, atol=TOL,
            disturbances=[push],
        )  # fmt: skip
        rec = sim.steps[0]
        h = 1e-5
        m, g, slope = model.meta["total_mass"], model.meta["gravity"], model.meta["slope"]
        gravity = g * np.array([0.0, np.sin(slope), -np.cos(slope)])  # modelgen.spec
        for t in np.linspace(push.t_start + 0.01, push.t_end - 0.01, 7):
            v_plus = model.com("stance", rec.trajectory(np.array([t + h]))[:, 0])[1]
            v_minus = model.com("stance", rec.trajectory(np.array([t - h]))[:, 0])[1]
            a_com = (v_plus - v_minus) / (2 * h)
            expected = m * a_com - m * gravity - forces
            x = rec.trajectory(np.array([t]))[:, 0]
            out = loop.probe(x[None, :], forces)[0]
            assert out[2] == pytest.approx(expected[2], rel=NEWTON_RTOL)
            assert out[3] == pytest.approx(np.hypot(expected[0], expected[1]), rel=NEWTON_RTOL)
        # leaving the push out (the former probe) misses by ~3 %: the check can fail
        unpushed = loop.probe(x[None, :], np.zeros(3))[0]
        assert abs(unpushed[3] - out[3]) > 100 * NEWTON_RTOL * out[3]


@pytest.mark.parametrize(
    ("x0", "options", "error"),
    [
        # the normal force becomes negative during the step (test_hybrid's case)
        (np.array([0.15, -0.3, -2.5, 1.0]), {}, ContactInfeasible),
        (COMPASS_GAIT, {"mu": 0.1}, ContactInfeasible),
        (COMPASS_GAIT, {"max_step_time": 0.2}, GuardNotReached),
    ],
)
def test_compass_failures_agree(x0: np.ndarray, options: dict[str, Any], error: type) -> None:
    model = _model("compass")
    caught = []
    for integrator in ("scipy", "compiled"):
        with pytest.raises(error) as info:
            simulate(model, None, "stance", x0, integrator=integrator, **options)
        caught.append(info.value)
    assert abs(caught[0].t - caught[1].t) < IMPACT_TIME_ATOL


def test_probe_reports_a_singular_decoupling_matrix_as_the_controller_does() -> None:
    model = _model("fivelink")
    orbit = load_orbit(model)
    H = model.B.T.copy()
    H[1] = H[0]  # two identical outputs: L_g L_f z has rank n_u - 1
    ctl = orbit.controller.with_parameters(xi={d: H.ravel(order="F") for d in model.domains})
    loop = compiled_loop(model, ctl, orbit.domain)
    assert loop is not None
    states = np.array([orbit.x0, orbit.x0])
    _s, _fn, _ft, _torque, singular = loop.contact_samples(states)
    assert singular is not None and singular[0] == 0
    with pytest.raises(DecouplingSingular) as expected:
        ctl.control(orbit.domain, orbit.x0)
    assert str(singular[1]).split(" (reciprocal")[0] == str(expected.value).split(" (recip")[0]
    # the regular controller: no singular sample, forces as the numpy model computes them
    loop = compiled_loop(model, orbit.controller, orbit.domain)
    assert loop is not None
    s, fn, ft, _torque, singular = loop.contact_samples(states)
    assert singular is None
    F = model.grf(orbit.domain, orbit.x0, orbit.controller.control(orbit.domain, orbit.x0))
    assert_allclose(fn, F[2], rtol=1e-12)
    assert_allclose(ft, np.hypot(F[0], F[1]), rtol=1e-12, atol=1e-12)
    assert_allclose(s, model.guard(orbit.domain, orbit.x0)[0], rtol=0, atol=1e-15)


def test_probe_rcond_is_the_exact_one_norm_condition_of_its_decoupling_matrix() -> None:
    """The probe's reciprocal condition numbers (C) against numpy's 1-norms of D and
    its inverse, on an observer stride of biped3d (6 x 6 decoupling matrices)."""
    model, _orbit, loop, seg, _z0 = _observer_segment(0.4)
    assert seg.steps is not None
    Z = seg.steps(np.linspace(0.0, seg.steps.t_max, 40)).T
    rcond = np.empty(len(Z))
    out = loop.probe(Z, rcond=rcond)
    m, first = model.n_u, 4 + model.n_u  # the four fields, the torques, then vec(D)
    D = out[:, first:].reshape(-1, m, m).transpose(0, 2, 1)  # column-major vec
    norms = [np.linalg.norm(X, 1, axis=(1, 2)) for X in (D, np.linalg.inv(D))]
    assert_allclose(rcond, 1.0 / (norms[0] * norms[1]), rtol=RCOND_RTOL)
    assert np.all(rcond > 0.0) and np.all(rcond < 1.0)
    with pytest.raises(ValueError, match="rcond must be"):
        loop.probe(Z, rcond=np.empty(3))


def test_batch_equals_single_calls() -> None:
    """Threads give exactly the single calls' results (the C code has no shared state)."""
    model = _model("biped3d")
    orbit = load_orbit(model)
    rng = np.random.default_rng(3)
    x0s = orbit.x0 + 1e-4 * rng.standard_normal((6, model.n_x)) * np.r_[np.zeros(9), np.ones(9)]
    batch = simulate_batch(model, orbit.controller, orbit.domain, x0s, workers=2, steps=2)
    for x0, sim in zip(x0s, batch, strict=True):
        single = simulate(model, orbit.controller, orbit.domain, x0, steps=2)
        assert isinstance(sim, Simulation)
        assert sim.t == single.t
        assert np.array_equal(sim.x, single.x)


def test_batch_of_pushes_equals_single_calls() -> None:
    """A small push map: one start, one push per simulation."""
    model = _model("compass")
    pushes = [
        [Disturbance(force=(0.0, f, 0.0), t_start=0.1, t_end=0.3, point="hip")]
        for f in (-4.0, 0.0, 4.0)
    ]
    batch = simulate_batch(model, None, "stance", COMPASS_GAIT, disturbances=pushes)
    for push, sim in zip(pushes, batch, strict=True):
        single = simulate(model, None, "stance", COMPASS_GAIT, disturbances=push)
        assert isinstance(sim, Simulation)
        assert sim.t == single.t and np.array_equal(sim.x, single.x)
    assert isinstance(batch[0], Simulation) and isinstance(batch[2], Simulation)
    assert batch[0].t != batch[2].t  # the pushes were felt


def test_batch_returns_failures_in_place() -> None:
    model = _model("compass")
    x0s = np.array([COMPASS_GAIT, [0.15, -0.3, -2.5, 1.0]])
    out = simulate_batch(model, None, "stance", x0s, errors="return")
    assert isinstance(out[0], Simulation)
    assert isinstance(out[1], ContactInfeasible)
    with pytest.raises(ContactInfeasible):
        simulate_batch(model, None, "stance", x0s)


def test_routes_agree_for_a_controller_on_another_slope() -> None:
    """A controller built for another slope walks that slope on both routes: its
    parameters are the plant's, in the field and in the contact forces alike."""
    model = _model("fivelink")
    orbit = load_orbit(model)
    ctl = orbit.controller
    steeper = VirtualConstraintController(
        model, ctl.curves, ctl.xi, ctl.gains, p=model.default_p + 0.02
    )
    _both(model, steeper, orbit.domain, orbit.x0, steps=1)


@pytest.mark.parametrize("integrator", ["scipy", "compiled"])
def test_model_parameters_beside_a_controller_are_refused(integrator: str) -> None:
    """``p`` is the unforced model's; a controller carries the plant's parameters."""
    from synth.errors import InvalidInput

    model = _model("fivelink")
    orbit = load_orbit(model)
    with pytest.raises(InvalidInput, match="p=") as info:
        simulate(
            model, orbit.controller, orbit.domain, orbit.x0, p=model.default_p + 0.02,
            integrator=integrator,
        )  # fmt: skip
    assert "\n" not in str(info.value)


def test_compiled_route_needs_a_known_feedback() -> None:
    from synth.errors import InvalidInput

    model = _model("compass")
    with pytest.raises(InvalidInput, match="explicit control"):
        simulate(
            model, None, "stance", COMPASS_GAIT, integrator="compiled", control=lambda *a: None
        )
    assert compiled_loop(model, object(), "stance") is None


def test_a_controllers_loop_is_built_once_and_carries_its_own_parameters() -> None:
    """compiled_loop keeps a controller's loop (a walk asks at every step), and a
    controller with other parameters gets its own loop with its own P."""
    model = _model("fivelink")
    ctl = load_orbit(model).controller
    domain = next(iter(ctl.curves))
    loop = compiled_loop(model, ctl, domain)
    assert loop is not None and compiled_loop(model, ctl, domain) is loop
    stiffer = ctl.with_parameters(gains=2.0 * np.asarray(ctl.gains))
    other = compiled_loop(model, stiffer, domain)
    assert other is not None and other is not loop
    for feedback, compiled in ((ctl, loop), (stiffer, other)):
        definition = loop_definition(model, feedback, domain)
        assert definition is not None
        assert_array_equal(compiled.P, definition.parameters)
    assert not np.array_equal(loop.P, other.P)


def test_generated_stepper_is_stamped_and_reproducible(tmp_path: Path) -> None:
    """The same loop generates the same C text (cache by content hash is sound)."""
    model = _model("compass")
    definition = loop_definition(model, None, "stance")
    assert definition is not None
    texts = []
    for folder in ("a", "b"):
        library = loop_library(model, definition, tmp_path / folder)
        texts.append(library.with_suffix(".c").read_text())
    assert texts[0] == texts[1]
    assert "Generated by synth.sim.stepper from templates/c/hybrid_stepper.c.jinja" in texts[0]
    assert model.meta["hash"] in texts[0]


def test_compile_failure_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(BuildError) as info:
        cached_library(tmp_path, "broken", lambda: "int f(void) { return }\n", key="x")
    message = str(info.value)
    assert "\n" not in message and "broken" in message
    assert not list((tmp_path / "_build").iterdir())


def test_libraries_compile_together_and_a_failure_leaves_only_the_good_ones(
    tmp_path: Path,
) -> None:
    """A batch compiles every missing library; a broken one is named, the others build."""
    good = "double f(double x) { return 2 * x; }\n"
    sources = [
        LibrarySource(tmp_path, "good", lambda: good, key="g"),
        LibrarySource(tmp_path, "broken", lambda: "int f(void) { return }\n", key="b"),
        LibrarySource(tmp_path, "also_good", lambda: good, key="a"),
    ]
    with pytest.raises(BuildError) as info:
        cached_libraries(sources)
    message = str(info.value)
    assert "\n" not in message and "broken" in message
    built = sorted(p.name.split("-")[0] for p in (tmp_path / "_build").glob("*.so"))
    assert built == ["also_good", "good"]
    assert not list((tmp_path / "_build").glob("broken*"))
    # cached now: the same sources without the broken one give the same paths, no compile
    paths = cached_libraries([sources[0], sources[2]])
    assert [p.exists() for p in paths] == [True, True]
    assert paths[0] == cached_library(tmp_path, "good", lambda: good, key="g")
