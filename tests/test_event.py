"""Event-based updates of the phase curves: the basis, the law and the linearization.

The basis (``synth.control.event``) is checked on its defining properties (zero value
and slope at the step's start, ``beta`` at its end, the mirror on the other leg), the
law on its bound and direction. ``B_d = dP_d/dbeta`` from the variational parameter
columns (``synth.analysis.event_jacobian``) is checked against central differences of
the event-located one-step map (``synth.sim.hybrid.simulate``), ``A_d`` against the
state-feedback factors of the same route, on fivelink and on biped3d with the orbit's
controller and the stored design's.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from synth.analysis.event_jacobian import EventJacobian, event_jacobian, pbh_singular_values
from synth.analysis.reference import state_feedback_jacobian
from synth.analysis.structure import yaw_column_error
from synth.control.event import (
    MID_STEP_SHAPE,
    PROBE_SHAPES,
    EventBasis,
    EventUpdate,
    shape_coefficients,
)
from synth.cycle import domain_cycle, stride_mirror
from synth.errors import InvalidInput
from synth.sim.hybrid import simulate
from synth.spectra import spectral_radius
from tests.tolerances import (
    EVENT_A_REPEAT_RTOL,
    EVENT_B_FD_RTOL,
    EVENT_BASIS_ATOL,
    EVENT_FD_STEP,
    EVENT_ORBIT_ATOL,
    EVENT_ROUNDOFF_RTOL,
    EVENT_TORQUE_RTOL,
    INTEGRATOR_TOL,
)

SEED = 20261212


def _model(name: str):
    import importlib

    return importlib.import_module(f"generated.{name}").model


def _orbit(name: str):
    from synth.gaits.orbit import load_orbit

    return load_orbit(_model(name))


def _basis(orbit, **options) -> EventBasis:
    return EventBasis(orbit.model, tuple(domain_cycle(orbit.model, orbit.domain)), **options)


def _orbit_starts(orbit) -> list[np.ndarray]:
    """x*_d of each step from the stored orbit alone: x0, then S_x x0 on alternate steps."""
    model = orbit.model
    S = stride_mirror(model, orbit.domain)
    return [orbit.x0 if k % 2 == 0 else S @ orbit.x0 for k in range(len(orbit.step_times))]


def _step(model, controller, domain: str, x: np.ndarray) -> np.ndarray:
    run = simulate(model, controller, domain, x, steps=1, rtol=INTEGRATOR_TOL, atol=INTEGRATOR_TOL)
    return run.x


def _fd_B(model, controller, basis: EventBasis, domain: str, x: np.ndarray) -> np.ndarray:
    h = EVENT_FD_STEP
    columns = []
    for e in np.eye(basis.size):
        plus = _step(model, basis.corrected(controller, domain, h * e), domain, x)
        minus = _step(model, basis.corrected(controller, domain, -h * e), domain, x)
        columns.append((plus - minus) / (2 * h))
    return np.column_stack(columns)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# ---------------------------------------------------------------- the basis
@pytest.mark.parametrize("shape", [*PROBE_SHAPES, MID_STEP_SHAPE, (4, 0), (2, 2)])
def test_shape_vanishes_with_zero_slope_at_the_start(shape: tuple[int, int]) -> None:
    from numpy.polynomial import chebyshev

    a, c = shape
    coefficients = shape_coefficients(a, c, 63)
    slope = chebyshev.chebder(coefficients)
    assert abs(chebyshev.chebval(-1.0, coefficients)) <= EVENT_BASIS_ATOL
    assert abs(chebyshev.chebval(-1.0, slope)) <= EVENT_BASIS_ATOL
    # the polynomial itself, at seeded points
    s = np.random.default_rng(SEED).uniform(-1, 1, 9)
    expected = ((1 + s) / 2) ** a * ((1 - s) / 2) ** c
    np.testing.assert_allclose(chebyshev.chebval(s, coefficients), expected, atol=EVENT_BASIS_ATOL)
    assert np.all(coefficients[a + c + 1 :] == 0.0)


def test_probe_coefficients_are_exact() -> None:
    # ((1 + s)/2)^3 = (5 T0 + 7.5 T1 + 3 T2 + 0.5 T3) / 16, dyadic: no rounding at all
    np.testing.assert_array_equal(
        shape_coefficients(3, 0, 6), [5 / 16, 15 / 32, 3 / 16, 1 / 32, 0.0, 0.0]
    )


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_corrected_curve_start_and_end(name: str) -> None:
    """Zero value and slope at the step's start, value E beta at its end, no output jump."""
    orbit = _orbit(name)
    ctl = orbit.controller
    basis = _basis(orbit, shapes=(*PROBE_SHAPES, MID_STEP_SHAPE))
    probe = _basis(orbit)
    rng = np.random.default_rng(SEED)
    for d, x_start in zip(basis.cycle, _orbit_starts(orbit), strict=True):
        beta = rng.uniform(-0.1, 0.1, basis.size)
        curve, new = ctl.curves[d], basis.corrected(ctl, d, beta).curves[d]
        q0, dq0, _ = curve(curve.tau_start)
        q1, dq1, _ = new(curve.tau_start)
        np.testing.assert_allclose(q1, q0, rtol=0, atol=EVENT_BASIS_ATOL)
        np.testing.assert_allclose(dq1, dq0, rtol=0, atol=EVENT_BASIS_ATOL)
        # the end moves by the cubic terms' beta only (the mid-step terms vanish there)
        n_joints = len(basis.joint_names)
        end = basis.joint_directions(d) @ beta[:n_joints]
        np.testing.assert_allclose(
            new(curve.tau_end)[0] - curve(curve.tau_end)[0], end, rtol=0, atol=EVENT_BASIS_ATOL
        )
        # the outputs and their rates at the step's start do not jump
        before = ctl.evaluate(d, x_start)
        after = basis.corrected(ctl, d, beta).evaluate(d, x_start)
        for key in ("z", "dz"):
            np.testing.assert_allclose(after[key], before[key], rtol=0, atol=EVENT_BASIS_ATOL)
        # with the cubic alone (zero second derivative at the start) neither do the torques
        cubic = probe.corrected(ctl, d, beta[: probe.size]).evaluate(d, x_start)["u"]
        scale = np.max(np.abs(before["u"]))
        np.testing.assert_allclose(cubic, before["u"], rtol=0, atol=EVENT_TORQUE_RTOL * scale)


def test_default_joints_are_the_actuated_ones() -> None:
    model = _model("biped3d")
    basis = EventBasis(model, ("R", "L"))
    rows = [model.coordinates.index(j) for j in basis.joint_names]
    np.testing.assert_array_equal(basis.joint_directions("R")[rows], np.eye(model.n_u))
    np.testing.assert_array_equal(model.B[rows], np.eye(model.n_u))
    assert basis.size == model.n_u
    assert EventBasis(model, ("R", "L"), ("qRK",), ((3, 0), (2, 1))).size == 2


def test_left_basis_is_the_mirror_of_the_right() -> None:
    orbit = _orbit("biped3d")
    model, ctl = orbit.model, orbit.controller
    S = model.symmetry
    basis = _basis(orbit, shapes=(*PROBE_SHAPES, MID_STEP_SHAPE))
    beta = np.random.default_rng(SEED).uniform(-0.1, 0.1, basis.size)
    np.testing.assert_array_equal(basis.delta("L", beta, 63), S @ basis.delta("R", beta, 63))
    right = basis.corrected(ctl, "R", beta).curves["R"]
    left = basis.corrected(ctl, "L", beta).curves["L"]
    np.testing.assert_array_equal(left.coefficients, right.mirrored(S).coefficients)
    # dC/dbeta is the flat form of the same correction
    for d in basis.cycle:
        flat = basis.delta(d, beta, 63).ravel(order="F")
        np.testing.assert_allclose(basis.directions(d, 63) @ beta, flat, atol=EVENT_BASIS_ATOL)


def test_zero_correction_is_the_nominal_controller() -> None:
    orbit = _orbit("fivelink")
    basis = _basis(orbit)
    assert basis.corrected(orbit.controller, orbit.domain, np.zeros(basis.size)) is (
        orbit.controller
    )
    coefficients = orbit.controller.curves[orbit.domain].coefficients
    np.testing.assert_array_equal(
        coefficients + basis.delta(orbit.domain, np.zeros(basis.size), coefficients.shape[1]),
        coefficients,
    )


def test_basis_rejects_bad_input() -> None:
    model = _model("biped3d")
    with pytest.raises(InvalidInput, match="a >= 2"):
        EventBasis(model, ("R", "L"), shapes=((1, 0),))
    with pytest.raises(InvalidInput, match="coordinates"):
        EventBasis(model, ("R", "L"), joints=("knee",))
    with pytest.raises(InvalidInput, match="cycle"):
        EventBasis(model, ("R", "X"))
    basis = EventBasis(model, ("R", "L"))
    with pytest.raises(InvalidInput, match="beta must be 6"):
        basis.delta("R", np.zeros(5), 63)
    with pytest.raises(InvalidInput, match="at least 4 coefficients"):
        basis.delta("R", np.zeros(6), 3)
    with pytest.raises(InvalidInput, match="is for model fivelink"):
        basis.corrected(_orbit("fivelink").controller, "R", np.ones(6))
    with pytest.raises(InvalidInput, match="not in the event basis cycle"):
        basis.corrected(_orbit("biped3d").controller, "X", np.ones(6))


# ---------------------------------------------------------------- the law
def _update(orbit, beta_max: float = 0.05, **options) -> EventUpdate:
    model = orbit.model
    basis = _basis(orbit)
    rng = np.random.default_rng(SEED)
    gains = {d: rng.normal(size=(basis.size, model.n_x)) for d in basis.cycle}
    starts = dict(zip(basis.cycle, _orbit_starts(orbit), strict=True))
    return EventUpdate(basis, gains, starts, beta_max, **options)


def test_scaling_keeps_direction_and_bound() -> None:
    orbit = _orbit("biped3d")
    update = _update(orbit)
    rng = np.random.default_rng(SEED + 1)
    for d in update.basis.cycle:
        x_star = update.starts[d]
        direction = rng.normal(size=orbit.model.n_x)
        raw = update.gains[d] @ direction
        # far: scaled onto the bound along the linear law's direction
        beta = update.beta(d, x_star + direction)
        assert np.max(np.abs(beta)) == pytest.approx(update.beta_max, rel=EVENT_ROUNDOFF_RTOL)
        np.testing.assert_allclose(
            beta * (np.max(np.abs(raw)) / update.beta_max), raw, rtol=EVENT_ROUNDOFF_RTOL
        )
        # near: the linear law itself (c = 1)
        small = direction * (0.5 * update.beta_max / np.max(np.abs(raw)))
        np.testing.assert_allclose(
            update.beta(d, x_star + small), update.gains[d] @ small, rtol=EVENT_ROUNDOFF_RTOL
        )
        assert not np.any(update.beta(d, x_star))
        ctl, beta0 = update.controller_for(orbit.controller, d, x_star)
        assert ctl is orbit.controller and not np.any(beta0)


def _region(update: EventUpdate, radius: float) -> dict[str, np.ndarray]:
    """A planted region: the ball of ``radius`` in a random metric per domain."""
    rng = np.random.default_rng(SEED + 2)
    n = update.model.n_x
    out = {}
    for d in update.basis.cycle:
        Q = rng.normal(size=(n, n))
        out[d] = (Q @ Q.T + np.eye(n)) / radius**2
    return out


def test_region_scaling_projects_onto_the_region_boundary() -> None:
    orbit = _orbit("biped3d")
    plain = _update(orbit, beta_max=1e3)  # a bound that never binds
    update = _update(orbit, beta_max=1e3, region=_region(plain, 0.1))  # |dx| >> ulp(x*)
    rng = np.random.default_rng(SEED + 3)
    for d in update.basis.cycle:
        P, x_star = update.region[d], update.starts[d]
        direction = rng.normal(size=orbit.model.n_x)
        level = float(direction @ P @ direction)
        inside = direction * (0.5 / np.sqrt(level))  # level 0.25: the linear law
        np.testing.assert_allclose(
            update.beta(d, x_star + inside), plain.beta(d, x_star + inside),
            rtol=EVENT_ROUNDOFF_RTOL,
        )  # fmt: skip
        # outside: the law at the boundary point along the same direction
        boundary = direction / np.sqrt(level)
        expected = plain.beta(d, x_star + boundary)
        for far in (2.0, 30.0):  # round-off relative to the vector's size
            np.testing.assert_allclose(
                update.beta(d, x_star + far * boundary), expected, rtol=0.0,
                atol=EVENT_ROUNDOFF_RTOL * np.max(np.abs(expected)),
            )  # fmt: skip
    tight = _update(orbit, beta_max=1e-6, region=update.region)  # the peak bound still holds
    for d in tight.basis.cycle:
        beta = tight.beta(d, tight.starts[d] + 0.1)
        assert np.max(np.abs(beta)) <= 1e-6 * (1 + EVENT_ROUNDOFF_RTOL)
    bad = dict(update.region)
    bad["R"] = bad["R"] + np.triu(np.ones_like(bad["R"]), 1)
    with pytest.raises(InvalidInput, match=r"region P\['R'\] is not symmetric"):
        _update(orbit, region=bad)


def test_modulo_yaw_ignores_the_heading() -> None:
    orbit = _orbit("biped3d")
    full, modulo = _update(orbit), _update(orbit, modulo_yaw=True)
    yaw = orbit.model.coordinates.index("qz")
    turn = np.zeros(orbit.model.n_x)
    turn[yaw] = 0.01
    for d in full.basis.cycle:
        x = full.starts[d] + turn
        assert not np.any(modulo.beta(d, x))
        assert np.any(full.beta(d, x))
        assert not np.any(modulo.gain(d)[:, yaw])
    with pytest.raises(InvalidInput, match="yaw coordinate"):
        _update(_orbit("fivelink"), modulo_yaw=True)


def test_observer_gets_the_same_curves() -> None:
    from synth.design.results import stored_design

    orbit = _orbit("biped3d")
    _, observer, _ = stored_design(orbit)
    assert observer is not None
    update = _update(orbit)
    x_hat = update.starts["L"] + 1e-3
    corrected, beta = update.observer_for(observer, "L", x_hat)
    expected, beta_ctl = update.controller_for(observer.controller, "L", x_hat)
    np.testing.assert_array_equal(beta, beta_ctl)
    for d in ("R", "L"):
        np.testing.assert_array_equal(
            corrected.controller.curves[d].coefficients, expected.curves[d].coefficients
        )
    assert corrected.gains is observer.gains
    same, _ = update.observer_for(observer, "L", update.starts["L"])
    assert same is observer


def test_update_round_trips_through_json() -> None:
    orbit = _orbit("biped3d")
    plain = _update(orbit, modulo_yaw=True)
    update = _update(orbit, modulo_yaw=True, region=_region(plain, 1e-2))
    for u in (plain, update):
        back = EventUpdate.from_dict(orbit.model, json.loads(json.dumps(u.to_dict())))
        assert back.to_dict() == u.to_dict()
    assert back.region is not None and update.region is not None
    for d in update.basis.cycle:
        np.testing.assert_array_equal(back.gains[d], update.gains[d])
        np.testing.assert_array_equal(back.starts[d], update.starts[d])
        np.testing.assert_array_equal(back.region[d], update.region[d])
    record = update.to_dict()
    record["gains"]["R"] = record["gains"]["R"][:-1]
    with pytest.raises(InvalidInput, match=r"event gain K\['R'\]"):
        EventUpdate.from_dict(orbit.model, record)
    with pytest.raises(InvalidInput, match="keys"):
        EventUpdate.from_dict(orbit.model, {"basis": update.basis.to_dict()})


# ---------------------------------------------------------------- the linearization
def test_pbh_on_a_planted_system() -> None:
    A = np.diag([0.9, 0.5, 0.0])
    B = np.array([[1.0], [0.0], [0.0]])
    values = dict(pbh_singular_values(A, B))
    assert set(values) == {0.9, 0.5}  # the zero mode is left out
    assert values[0.5] <= EVENT_ROUNDOFF_RTOL  # not reachable from B
    # [A - 0.9 I, B] has rows (0 0 0 1), (0 -0.4 0 0), (0 0 -0.9 0): sigma_min 0.4
    assert values[0.9] == pytest.approx(0.4, rel=EVENT_ROUNDOFF_RTOL)


def test_stride_matrices_lift_the_step_recursion() -> None:
    """The lifted (A, B) against x_{d+1} = A_d x_d + B_d beta_d stepped through the cycle."""
    rng = np.random.default_rng(SEED)
    n, m, steps = 5, 2, 3
    A = tuple(rng.normal(size=(n, n)) for _ in range(steps))
    B = tuple(rng.normal(size=(n, m)) for _ in range(steps))
    starts = tuple(np.zeros(n) for _ in range(steps))
    jac = EventJacobian(("a", "b", "c"), A, B, starts, (1.0,) * steps, None)  # type: ignore[arg-type]
    x0, betas = rng.normal(size=n), [rng.normal(size=m) for _ in range(steps)]
    x = x0
    for A_d, B_d, beta in zip(A, B, betas, strict=True):
        x = A_d @ x + B_d @ beta
    A_s, B_s = jac.stride_matrices()
    np.testing.assert_allclose(A_s @ x0 + B_s @ np.concatenate(betas), x, rtol=EVENT_ROUNDOFF_RTOL)


def _check_linearization(orbit, controller, jac: EventJacobian) -> None:
    model = orbit.model
    basis = _basis(orbit)
    ref = state_feedback_jacobian(model, controller, orbit.domain, orbit.x0)
    scale = np.max(np.abs(ref.P))
    for A_d, M_d in zip(jac.A, ref.factors, strict=True):
        assert np.max(np.abs(A_d - M_d)) <= EVENT_A_REPEAT_RTOL * scale
    A, B = jac.stride_matrices()
    assert np.max(np.abs(A - ref.P)) <= EVENT_A_REPEAT_RTOL * scale
    assert B.shape == (model.n_x, len(jac.domains) * basis.size)
    starts = _orbit_starts(orbit)
    n = len(jac.domains)
    for k, d in enumerate(jac.domains):
        # the event-located nominal start is the stored orbit's
        np.testing.assert_allclose(jac.starts[k], starts[k], rtol=0, atol=EVENT_ORBIT_ATOL)
        # beta = 0: the one-step map closes on the orbit
        end = _step(model, controller, d, starts[k])
        np.testing.assert_allclose(end, starts[(k + 1) % n], rtol=0, atol=EVENT_ORBIT_ATOL)
        assert _rel(_fd_B(model, controller, basis, d, starts[k]), jac.B[k]) <= EVENT_B_FD_RTOL


@pytest.fixture(scope="module")
def fivelink() -> tuple:
    orbit = _orbit("fivelink")
    return orbit, event_jacobian(
        orbit.model, orbit.controller, orbit.domain, orbit.x0, _basis(orbit)
    )


def test_fivelink_linearization(fivelink: tuple) -> None:
    orbit, jac = fivelink
    _check_linearization(orbit, orbit.controller, jac)
    assert jac.B[0].shape == (orbit.model.n_x, 4)


def test_fivelink_compiled_parameter_columns(fivelink: tuple) -> None:
    """The compiled field (C, with f_C) gives the same A and B (first use compiles)."""
    orbit, jac = fivelink
    fast = event_jacobian(
        orbit.model, orbit.controller, orbit.domain, orbit.x0, _basis(orbit), compiled=True,
        step_times=orbit.step_times,
    )  # fmt: skip
    assert _rel(fast.B[0], jac.B[0]) <= EVENT_A_REPEAT_RTOL
    assert _rel(fast.A[0], jac.A[0]) <= EVENT_A_REPEAT_RTOL


def test_linearization_rejects_another_cycle(fivelink: tuple) -> None:
    orbit, _ = fivelink
    other = EventBasis(_model("biped3d"), ("R", "L"))
    with pytest.raises(InvalidInput, match="event basis"):
        event_jacobian(orbit.model, orbit.controller, orbit.domain, orbit.x0, other)


@pytest.mark.parametrize("which", ["orbit", "design"])
def test_biped3d_linearization(which: str) -> None:
    from synth.design.results import design_path, load_result, stored_design

    orbit = _orbit("biped3d")
    controller = orbit.controller if which == "orbit" else stored_design(orbit)[0]
    jac = event_jacobian(orbit.model, controller, orbit.domain, orbit.x0, _basis(orbit))
    _check_linearization(orbit, controller, jac)
    if which == "design":
        # the stride map modulo yaw has the stored design's radius (its CVODES A11)
        result = load_result(design_path(orbit.model)).controller
        assert result is not None and result.modulo_yaw
        A = np.delete(np.delete(jac.stride_matrices()[0], 0, axis=0), 0, axis=1)
        assert spectral_radius(A) == pytest.approx(
            result.spectral_radius_reference, rel=EVENT_A_REPEAT_RTOL
        )
        # Proposition 1: the yaw column of the full-state stride map is e_yaw (eigenvalue 1)
        assert yaw_column_error(jac.stride_matrices()[0], 0) <= EVENT_A_REPEAT_RTOL
