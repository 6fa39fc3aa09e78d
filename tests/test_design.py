"""Synthesis on real models (synth.design): fivelink's observer from an unstable
seed, fivelink's controller refusal, one real BMI step on biped3d, the feedback measure's
derivative against central differences, the gauge-fixed basis, and result files.

Certificates are rechecked here from the returned parameters: the true Jacobian is
recomputed from the saved-and-loaded controller or observer, not read off the result.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from synth.analysis.linearization import OrbitLinearization
from synth.analysis.sensitivity import controller_parameter_maps, observer_parameter_maps
from synth.control.observer import high_gain_directions, high_gain_observer
from synth.control.virtual_constraints import mirror_output_matrix, output_gains
from synth.design.controller import (
    gauge_fixed_basis,
    regauged_outputs,
    screen_outputs,
    structured_outputs,
    synthesize_controller,
)
from synth.design.feedback import feedback_constraint, feedback_gains
from synth.design.observer import (
    estimation_error_test,
    seed_observer_gains,
    synthesize_observer,
)
from synth.design.options import (
    DESIGN_COLLOCATION_TOL,
    OBSERVER_REDUCTION,
    OBSERVER_TEST_STEPS,
    ControllerOptions,
    ObserverOptions,
)
from synth.design.results import (
    DesignFileError,
    DesignResult,
    controller_from_result,
    load_result,
    observer_from_result,
    save_result,
    stored_design,
)
from synth.design.run import design
from synth.design.settings import DesignSettingsError, load_settings, settings_for
from synth.errors import InvalidInput, SynthesisError
from synth.gaits.orbit import load_orbit
from synth.synthesis.certificates import lyapunov_rate
from tests.tolerances import DESIGN_FEEDBACK_FD_RTOL, DESIGN_RECOMPUTE_RTOL, REGAUGE_A11_RTOL


def assert_certifies(A: np.ndarray, W: np.ndarray, rate: float, kappa: float) -> None:
    """``A W A^T <= rate^2 W`` and ``I <= W <= kappa I``, by numpy eigenvalues."""
    eig = np.linalg.eigvalsh(W)
    assert eig[0] >= 1 - 1e-6 and eig[-1] <= kappa * (1 + 1e-6)
    gap = rate**2 * W - A @ W @ A.T
    assert np.linalg.eigvalsh(0.5 * (gap + gap.T))[0] >= -1e-9 * np.linalg.norm(W, 2)


def _refuse(constant: str) -> None:
    raise ValueError(f"non-standard JSON constant {constant}")


#: The stored no-yaw observers' A22 recomputed on a fresh collocation (tolerance
#: DESIGN_COLLOCATION_TOL = 1e-8) against the design's: the two meshes agree to the
#: collocation tolerance, so rho and the certified rate to 1e-6 relative.
STORED_A22_RTOL = 1e-6
#: Prop. 1.1 on the stored gains: the yaw column of A22 is e_yaw to round-off of the
#: collocation (as tests/test_linearization.py's YAW_COLUMN_TOL).
STORED_YAW_COLUMN_TOL = 1e-10
#: The stored no-yaw observers' walks from the 90 % starts: the yaw estimation error e1
#: between the ends of steps 50 and 100 (rad), and every other estimation error at the
#: end of step 10 (rad, rad/s). A millionth is far below any IMU's resolution and far
#: above the integration error (~1e-12 after 100 steps).
NO_YAW_E1_DRIFT = 1e-6
NO_YAW_ERROR_10 = 1e-6
#: fivelink's seed bandwidth (rad/s): an unstable high-gain observer (rho(A22) > 1).
FIVELINK_SEED_BANDWIDTH = 6.0
#: fivelink's linear observer target (every link's pitch measured). Where the certified
#: rate stalls (kappa 1e6) depends on the BLAS kernels' rounding, between 0.10 and 0.22
#: on the kernels seen; 0.25 lies above every stall seen.
FIVELINK_OBSERVER_TARGET = 0.25


@pytest.fixture(scope="module")
def fivelink() -> tuple:
    from generated.fivelink import model

    orbit = load_orbit(model)
    options = ObserverOptions(
        components=("pitch",),
        bandwidth=FIVELINK_SEED_BANDWIDTH,
        target_radius=FIVELINK_OBSERVER_TARGET,
        nonlinear_check=False,
        structure="full",  # every entry of L0 (the paper's eta)
    )
    measurement = options.measurement(model)
    maps = observer_parameter_maps(model, measurement)
    seed = seed_observer_gains(model, measurement, orbit.x0[: model.n_q], options.bandwidth, maps)
    lin = OrbitLinearization.prepare(
        model, orbit.controller, orbit.domain, orbit.x0, orbit.step_times,
        measurement=measurement, gains=seed, tol=DESIGN_COLLOCATION_TOL,
    )  # fmt: skip
    return model, orbit, lin, options, seed


def test_fivelink_observer_from_unstable_seed(fivelink: tuple, tmp_path) -> None:
    model, orbit, lin, options, seed = fivelink
    assert lin.error_jacobian(seed).spectral_radius > 1.0
    lines: list[str] = []
    result = synthesize_observer(lin, orbit, options, lines.append, seed)
    assert result.converged, result.reason
    assert result.spectral_radius_initial > 1.0
    assert result.effective_parameters == model.n_x * 5  # eps fixed
    assert len(lines) == len(result.iterations) and all("\n" not in s for s in lines)
    # the saved, loaded observer has the claimed spectrum (recomputed here)
    path = save_result(DesignResult(None, result), tmp_path / "design.json")
    json.loads(path.read_text(), parse_constant=_refuse)  # strict JSON: no NaN literals
    loaded = load_result(path).observer
    assert loaded is not None
    assert math.isnan(loaded.spectral_radius_reference)  # written as null, restored
    assert json.dumps(loaded.to_json()) == json.dumps(result.to_json())  # NaN-safe
    observer = observer_from_result(loaded, orbit)
    A22 = lin.error_jacobian(observer.gains).A22
    rho = float(np.max(np.abs(np.linalg.eigvals(A22))))
    assert rho <= FIVELINK_OBSERVER_TARGET
    assert rho == pytest.approx(result.spectral_radius_final, rel=DESIGN_RECOMPUTE_RTOL)
    # the direct Lyapunov certificate, recomputed: W from the last step proves rho < 1
    cert = result.certificate
    assert cert is not None and cert.stable
    assert cert.lyapunov_rate >= rho  # a bound on rho
    assert cert.W_condition < 1e10
    # accepted steps decrease the certified rate of the true A22; rejected ones name why
    for it in result.iterations:
        if it.accepted:
            assert it.rate < it.rate_before
        else:
            assert it.why
    # the stored W re-checked here: A22 W A22^T <= rate^2 W, I <= W <= kappa I
    W = np.asarray(loaded.W)
    assert_certifies(A22, W, loaded.certified_rate, loaded.kappa)
    assert loaded.certified_rate < 1.0
    powers = [np.linalg.norm(np.linalg.matrix_power(A22, k), 2) for k in range(1, 200)]
    assert loaded.transient_bound == pytest.approx(max(powers), rel=1e-9)
    assert max(powers) <= math.sqrt(loaded.kappa) * (1 + 1e-9)


def test_fivelink_observer_by_the_trace_rate(fivelink: tuple, tmp_path) -> None:
    from synth.synthesis.trace import trace_rate

    model, orbit, lin, options, seed = fivelink
    options = replace(options, method="trace", bfgs_evaluations=200)
    result = synthesize_observer(lin, orbit, options, None, seed)
    assert result.converged, result.reason
    assert result.notes["evaluations"] <= 200 and not result.iterations
    assert result.method == "trace"
    # recomputed from the saved, loaded observer
    path = save_result(DesignResult(None, result), tmp_path / "design.json")
    loaded = load_result(path).observer
    assert loaded is not None
    A22 = lin.error_jacobian(observer_from_result(loaded, orbit).gains).A22
    rho = float(np.max(np.abs(np.linalg.eigvals(A22))))
    assert rho <= FIVELINK_OBSERVER_TARGET < result.spectral_radius_initial
    assert rho == pytest.approx(result.spectral_radius_final, rel=DESIGN_RECOMPUTE_RTOL)
    # the stored W is the trace certificate of that A22: I <= W, tr W = kappa
    rate = trace_rate(A22, loaded.kappa)
    assert rate.rate <= FIVELINK_OBSERVER_TARGET
    np.testing.assert_allclose(np.asarray(loaded.W), rate.W, rtol=1e-9)
    assert_certifies(A22, np.asarray(loaded.W), rate.rate * (1 + 1e-9), loaded.kappa)
    with pytest.raises(InvalidInput, match="observer kappa 10 must exceed the dimension 10"):
        synthesize_observer(lin, orbit, replace(options, kappa=10.0), None, seed)
    with pytest.raises(InvalidInput, match="observer method must be one of bmi, trace"):
        ObserverOptions(method="newton")


def test_design_keeps_a_design_whose_reference_check_fails(fivelink: tuple, monkeypatch) -> None:
    """A failed CVODES re-check is recorded (NaN reference, the error), the design kept."""
    import synth.design.run as run_module
    from synth.errors import IntegrationFailed

    model, orbit, _, options, _ = fivelink

    def failing(*_args: object, **_kwargs: object) -> float:
        raise IntegrationFailed(model.name, "stance", 0.5, "variational equation: CV_TOO_MUCH_WORK")

    monkeypatch.setattr(run_module, "reference_radius", failing)
    result, _ = design(model, orbit, None, replace(options, max_iterations=1))
    obs = result.observer
    assert obs is not None and math.isnan(obs.spectral_radius_reference)
    assert obs.notes["reference_agrees"] is False
    assert "CV_TOO_MUCH_WORK" in obs.notes["reference_error"]
    assert math.isfinite(obs.spectral_radius_final) and obs.iterations


@pytest.fixture(scope="module")
def biped3d_observed() -> tuple:
    """biped3d's orbit tabulated with the 15 IMU angles, in the stored design's loop."""
    from generated.biped3d import model

    orbit = load_orbit(model)
    controller, _, _ = stored_design(orbit)
    options = ObserverOptions()
    measurement = options.measurement(model)
    lin = OrbitLinearization.from_orbit(
        orbit, controller=controller, measurement=measurement, tol=DESIGN_COLLOCATION_TOL
    )
    return model, orbit, lin, options


def test_biped3d_observer_step_in_the_channel_family(biped3d_observed: tuple) -> None:
    """One BMI step from the 10 rad/s seed moves (a, b) of L0 = [C+ diag(a); C+ diag(b)]."""
    model, orbit, lin, options = biped3d_observed
    result = synthesize_observer(lin, orbit, replace(options, max_iterations=1))
    assert result.effective_parameters == 2 * lin.measurement.size  # 30: (a, b) per angle
    assert result.spectral_radius_initial >= 100.0  # the seed is unstable
    (step,) = result.iterations
    assert step.accepted, step.why
    assert step.rate < step.rate_before
    # recomputed: the designed gains' rho, and the gains still in the family
    gains = observer_from_result(result, orbit, lin.controller).gains
    rho = float(np.max(np.abs(np.linalg.eigvals(lin.error_jacobian(gains).A22))))
    assert rho == pytest.approx(result.spectral_radius_final, rel=DESIGN_RECOMPUTE_RTOL)
    assert rho < 1e-2 * result.spectral_radius_initial
    C = lin.measurement.directions(model, orbit.x0[: model.n_q])
    D = high_gain_directions(C, model.n_x).reshape(2 * C.shape[0], -1)
    L0 = gains.L0[orbit.domain].ravel()
    ab, *_ = np.linalg.lstsq(D.T, L0, rcond=None)
    np.testing.assert_allclose(D.T @ ab, L0, rtol=0, atol=1e-9 * np.abs(L0).max())


def test_biped3d_nonlinear_observer_test(biped3d_observed: tuple) -> None:
    """From the paper's 0.1x and 1.9x starts: 40 rad/s passes, the 10 rad/s seed falls."""
    model, orbit, lin, _ = biped3d_observed
    measurement = lin.measurement
    q0 = orbit.x0[: model.n_q]
    fast = high_gain_observer(lin.controller, measurement, q0, 40.0)
    check = estimation_error_test(model, fast, orbit.domain, orbit.x0)
    assert check["passed"], check
    assert [s["velocity_error"] for s in check["starts"]] == [-0.9, 0.9]
    assert check["steps_walked"] == OBSERVER_TEST_STEPS
    assert check["reduction_step5"] <= OBSERVER_REDUCTION
    assert check["required"] == {"reduction_step5": OBSERVER_REDUCTION, "steps": 100, "mu": 0.6}
    slow = high_gain_observer(lin.controller, measurement, q0, 10.0)
    check = estimation_error_test(model, slow, orbit.domain, orbit.x0, steps=3)
    assert not check["passed"]
    assert check["steps_walked"] < 3
    # each walk ends by a named contact violation (here slips: mu = 0.6 is enforced)
    contact = re.compile(r"friction exceeded|normal force|impulse")
    assert all(contact.search(s["failure"]) for s in check["starts"]), check["starts"]


def test_fivelink_gait_sets_rho_a11(fivelink: tuple) -> None:
    """One degree of underactuation: H cannot change A11; the result says so, no steps."""
    _, orbit, lin, _, _ = fivelink
    result = synthesize_controller(lin, orbit, ControllerOptions())
    rho = lin.state_jacobian().spectral_radius  # A11 at xi0, the orbit's own
    assert result.reason.startswith(f"the gait sets rho(A11) = {rho:.6g}: dA11/dxi vanishes")
    assert "1 degree(s) of underactuation" in result.reason and "\n" not in result.reason
    assert result.iterations == () and result.parameters == result.initial_parameters
    assert result.method == "gait-fixed"
    assert result.spectral_radius_final == pytest.approx(rho, rel=1e-12)
    assert result.converged == (rho <= ControllerOptions().target_radius)


# ---------------------------------------------------------------- biped3d
@pytest.fixture(scope="module")
def biped3d() -> tuple:
    from generated.biped3d import model

    orbit = load_orbit(model)
    lin = OrbitLinearization.prepare(
        model, orbit.controller, orbit.domain, orbit.x0, orbit.step_times,
        tol=DESIGN_COLLOCATION_TOL,
    )  # fmt: skip
    return model, orbit, lin


def test_gauge_fixed_basis(biped3d: tuple) -> None:
    model, _, _ = biped3d
    maps = controller_parameter_maps(model)
    m, n_q = model.n_u, model.n_q
    unactuated = n_q - m
    # xi0 (H = B^T) and torso-angle outputs (stance hip rows -> torso pitch and roll,
    # an actuated block H B of rank 4): the slice works for both
    H0 = {d: model.B.T.copy() for d in model.domains}
    torso = model.B.T.copy()
    for joint, angle in (("qRHS", "qx"), ("qRHF", "qy")):
        row = list(model.actuated).index(joint)
        torso[row] = 0.0
        torso[row, model.coordinates.index(angle)] = 1.0
    H_torso = {"R": torso, "L": mirror_output_matrix(torso, model.symmetry, model.B)}
    for H in (H0, H_torso):
        for zero, size in (((), m * unactuated), ((0,), m * (unactuated - 1))):
            N = gauge_fixed_basis(model, maps, H, zero)
            assert N.shape == (m * n_q, size)
            for k in range(N.shape[1]):
                for d, Pi in maps.items():
                    dH = (Pi @ N[:, k]).reshape(m, n_q, order="F")
                    assert np.max(np.abs(dH @ H[d].T)) <= 1e-12  # no gauge component
                    if zero:
                        assert np.max(np.abs(dH[:, 0])) <= 1e-12


def test_feedback_constraint_gradient_matches_fd(biped3d: tuple) -> None:
    """d sigma_max(K_k)/d theta of the top stage vs central differences."""
    model, orbit, lin = biped3d
    maps = controller_parameter_maps(model)
    theta = np.asarray(orbit.controller.xi[orbit.domain], dtype=float)

    def xi(t: np.ndarray) -> dict:
        return {d: maps[d] @ t for d in maps}

    gains = feedback_gains(lin, xi(theta))
    d0, idx = max(
        ((d, np.unravel_index(np.argmax(g), g.shape)) for d, g in gains.items()),
        key=lambda item: gains[item[0]][item[1]],
    )
    G, h = feedback_constraint(lin, xi(theta), maps, limit=2.0 * gains[d0][idx], rows=1)
    rng = np.random.default_rng(3)
    direction = rng.normal(size=theta.shape)
    step = 1e-6
    plus = feedback_gains(lin, xi(theta + step * direction))[d0][idx]
    minus = feedback_gains(lin, xi(theta - step * direction))[d0][idx]
    fd = (plus - minus) / (2 * step)
    assert G[0] @ direction == pytest.approx(fd, rel=DESIGN_FEEDBACK_FD_RTOL)
    assert h[0] > 0.0


def test_biped3d_one_bmi_step_lowers_the_true_radius(biped3d: tuple, tmp_path) -> None:
    model, orbit, lin = biped3d
    # plain steps: an extrapolated one re-prepares the mesh, and the recomputation below
    # on this fixture's mesh would then differ by the collocation error. A few
    # iterations: a rejected trial (too long for the first trust radius) shrinks it.
    options = ControllerOptions(max_iterations=4, max_step_scale=1.0)
    result = synthesize_controller(lin, orbit, options)
    accepted = [it for it in result.iterations if it.accepted]
    assert accepted, [it.why for it in result.iterations]
    step = accepted[0]
    assert step.rate < step.rate_before  # certified rate of the true A11 with the step's W
    assert result.effective_parameters == 18  # the 36 gauge directions are fixed
    assert result.feedback_final is not None and result.feedback_limit is not None
    assert result.feedback_final <= result.feedback_limit
    # recompute the true A11 from the saved, loaded controller
    path = save_result(DesignResult(result, None), tmp_path / "design.json")
    controller = controller_from_result(load_result(path).controller, orbit)
    A11 = lin.state_jacobian(controller.xi).A11
    rho = float(np.max(np.abs(np.linalg.eigvals(A11))))
    assert rho == pytest.approx(result.spectral_radius_final, rel=DESIGN_RECOMPUTE_RTOL)
    assert rho < result.spectral_radius_initial
    # the last step's W bounds the true A11 (direct certificate; rho > 1 here, so no proof)
    assert result.certificate is not None
    assert result.certificate.lyapunov_rate >= rho * (1 - DESIGN_RECOMPUTE_RTOL)
    assert_certifies(A11, np.asarray(result.W), result.certified_rate * (1 + 1e-9), result.kappa)
    assert lyapunov_rate(A11, np.eye(A11.shape[0])) >= rho * (1 - DESIGN_RECOMPUTE_RTOL)


def test_screened_result_reports_the_initial_spectrum_of_its_start(biped3d: tuple) -> None:
    """With screening, the initial radius and eigenvalues both describe ``initial_parameters``.

    The screening moves the BMI's start away from the initial parameters; the result's
    initial spectrum must still be the one of the initial parameters (recomputed here).
    """
    model, orbit, lin = biped3d
    torso = (("qRHS", "qx"), ("qRHF", "qy"))
    options = ControllerOptions(
        max_iterations=0, outputs=torso, screen_starts=1, screen_evaluations=25
    )
    result = synthesize_controller(lin, orbit, options)
    largest = math.hypot(*result.eigenvalues_initial[0])
    assert largest == pytest.approx(result.spectral_radius_initial, rel=DESIGN_RECOMPUTE_RTOL)
    moved = result.notes["spectral_radius_bmi_start"]  # the screening moved the start
    assert moved != pytest.approx(result.spectral_radius_initial, rel=DESIGN_RECOMPUTE_RTOL)
    xi = {d: np.asarray(v) for d, v in result.initial_parameters["xi"].items()}
    A11 = lin.state_jacobian(xi).A11
    eig = np.linalg.eigvals(A11)
    eig = eig[np.argsort(-np.abs(eig), kind="stable")]
    assert result.spectral_radius_initial == pytest.approx(
        np.abs(eig[0]), rel=DESIGN_RECOMPUTE_RTOL
    )
    stored = np.array([complex(re, im) for re, im in result.eigenvalues_initial])
    # against the largest: A11 also has round-off eigenvalues near zero
    np.testing.assert_allclose(stored, eig, rtol=0, atol=DESIGN_RECOMPUTE_RTOL * np.abs(eig[0]))


def test_regauged_outputs_keep_the_row_space_and_the_closed_loop(biped3d: tuple) -> None:
    model, orbit, lin = biped3d
    m, n_q = model.n_u, model.n_q
    maps = controller_parameter_maps(model)
    start = {d: np.asarray(v) for d, v in lin.controller.xi.items()}
    theta0 = np.linalg.lstsq(
        np.vstack([maps[d] for d in lin.domains]),
        np.concatenate([start[d] for d in lin.domains]),
        rcond=None,
    )[0]
    H0 = {d: v.reshape(m, n_q, order="F") for d, v in start.items()}
    basis = gauge_fixed_basis(model, maps, H0)
    # a far point of the slice: entries ~1e3, as a long BFGS run reaches
    direction = basis @ np.random.default_rng(3).standard_normal(basis.shape[1])
    theta = theta0 + 1e3 * direction / np.linalg.norm(direction)
    far = {d: Pi @ theta for d, Pi in maps.items()}
    out = regauged_outputs(far, start, m)
    for d in lin.domains:
        H, Hr = far[d].reshape(m, n_q, order="F"), out[d].reshape(m, n_q, order="F")
        np.testing.assert_allclose(Hr @ Hr.T, H0[d] @ H0[d].T, atol=1e-9)
        # the same row space: H_r = T H with T invertible
        T = Hr @ np.linalg.pinv(H)
        np.testing.assert_allclose(T @ H, Hr, atol=1e-9)
    # and the same closed loop: A11 unchanged
    A_far, A_out = lin.state_jacobian(far).A11, lin.state_jacobian(out).A11
    assert np.max(np.abs(A_out - A_far)) <= REGAUGE_A11_RTOL * np.max(np.abs(A_far))


def test_biped3d_trace_rate_descent_certifies_its_bound(biped3d: tuple, tmp_path) -> None:
    from synth.synthesis.trace import trace_rate

    model, orbit, lin = biped3d
    # tol 1e-6 keeps the six steps within the fixture's mesh: the final Jacobian is not
    # re-prepared here (the re-prepare runs in every bench.design design)
    options = ControllerOptions(method="trace", bfgs_evaluations=6, kappa=900.0, tol=1e-6)
    result = synthesize_controller(lin, orbit, options)
    assert result.method == "trace"
    history = result.notes["bfgs"]["history"]
    assert len(history) >= 2 and all(b <= a for a, b in zip(history, history[1:], strict=False))
    assert history[-1] < history[0]
    # recompute the true A11 from the saved, loaded controller and its trace rate
    path = save_result(DesignResult(result, None), tmp_path / "design.json")
    controller = controller_from_result(load_result(path).controller, orbit)
    A11 = lin.state_jacobian(controller.xi).A11
    rate = trace_rate(A11, options.kappa).rate
    assert rate == pytest.approx(history[-1], rel=DESIGN_RECOMPUTE_RTOL)
    assert rate < trace_rate(lin.state_jacobian().A11, options.kappa).rate
    # the stored W certifies that rate with I <= W <= kappa I, hence the transient bound
    assert_certifies(A11, np.asarray(result.W), rate * (1 + 1e-9), options.kappa)
    power = np.eye(A11.shape[0])
    for k in range(1, 60):
        power = power @ A11
        assert np.linalg.norm(power, 2) <= math.sqrt(options.kappa) * rate**k * (1 + 1e-6)
    with pytest.raises(InvalidInput, match="kappa 10 must exceed the dimension"):
        synthesize_controller(lin, orbit, ControllerOptions(method="trace", kappa=10.0))


def test_design_refuses_the_orbit_of_another_model(biped3d: tuple) -> None:
    from generated.fivelink import model as fivelink_model

    _, orbit, _ = biped3d
    with pytest.raises(InvalidInput, match="^fivelink: the orbit is for model biped3d"):
        design(fivelink_model, orbit, None, None, reference=False)


def test_result_of_another_orbit_is_refused(biped3d: tuple, tmp_path) -> None:
    _, orbit, lin = biped3d
    result = synthesize_controller(lin, orbit, ControllerOptions(max_iterations=0))
    assert result.iterations == () and not result.converged
    other = replace(result, orbit_hash="0" * 64)
    match = "^biped3d: controller design: orbit_hash: made for another orbit"
    with pytest.raises(DesignFileError, match=match) as info:
        controller_from_result(other, orbit)
    assert info.value.refresh == "design"  # the CLI names `synth design ...`
    with pytest.raises(InvalidInput, match="holds no observer"):
        observer_from_result(result, orbit)


def test_result_files_load_old_and_refuse_malformed(biped3d: tuple, tmp_path) -> None:
    """The stored file loads and its W certifies its A11; bad fields are one line each."""
    model, orbit, lin = biped3d
    stored = load_result(model.package_dir / "design.json")
    assert stored.controller is not None and stored.controller.W is not None
    ctl_stored = stored.controller
    # the stored file keeps the method among its notes: it sets the field
    assert ctl_stored.method == "bmi" and "method" not in ctl_stored.notes
    designed = controller_from_result(ctl_stored, orbit)
    # the design's own output gains (its settings may differ from the orbit's)
    np.testing.assert_array_equal(designed.gains, ctl_stored.parameters["gains"])
    chosen = settings_for(model)[0].settling_time
    expected = orbit.controller.gains if chosen is None else output_gains(chosen)
    np.testing.assert_allclose(designed.gains, expected, rtol=1e-15)
    stored_lin = OrbitLinearization.from_orbit(
        orbit, controller=designed, tol=DESIGN_COLLOCATION_TOL
    )
    A11 = stored_lin.state_jacobian(designed.xi).A11
    if ctl_stored.modulo_yaw:
        yaw = model.coordinates.index(ctl_stored.notes["yaw_coordinate"])
        k = stored_lin.section.index(yaw)  # A11 drops the dependent coordinate
        A11 = np.delete(np.delete(A11, k, axis=0), k, axis=1)
    assert_certifies(A11, np.asarray(ctl_stored.W), ctl_stored.certified_rate * (1 + 1e-6),
                     ctl_stored.kappa)  # fmt: skip

    result = synthesize_controller(lin, orbit, ControllerOptions(max_iterations=0))
    good = json.loads(save_result(DesignResult(result, None), tmp_path / "d.json").read_text())
    assert ["controller", "spectral_radius_reference"] in [p for p, _ in good["non_finite"]]
    assert good["controller"]["method"] == "bmi" and "method" not in good["controller"]["notes"]
    bad = tmp_path / "bad.json"
    ctl = good["controller"]
    legacy = {k: v for k, v in ctl.items() if k != "method"}
    legacy["notes"] = {**ctl["notes"], "method": "fixed by the gait"}
    bad.write_text(json.dumps({**good, "controller": legacy}))
    loaded = load_result(bad).controller
    assert loaded is not None and loaded.method == "gait-fixed" and "method" not in loaded.notes

    def refused(record: object, match: str) -> None:
        bad.write_text(json.dumps(record))
        with pytest.raises(DesignFileError, match=f"^{re.escape(str(bad))}: {match}") as info:
            load_result(bad)
        assert "\n" not in str(info.value)

    refused({**good, "format": 2}, "format: format 2 is not 3 .made by another version of synth")
    refused({**good, "controller": {**ctl, "method": "newton"}}, r"controller\.method: must be")
    refused({**good, "controller": {**ctl, "spectral_radius_final": "0.5"}},
            r"controller\.spectral_radius_final: must be a number")  # fmt: skip
    refused({**good, "controller": {k: v for k, v in ctl.items() if k != "reason"}},
            r"controller\.reason: missing")  # fmt: skip
    refused({**good, "controller": {**ctl, "kind": "observer"}}, r"controller\.kind: must be")
    refused({**good, "controller": {**ctl, "colour": "red"}}, r"controller\.colour: unknown field")
    refused({**good, "options": []}, "options: must be a JSON object")
    refused({**good, "non_finite": [[["controller", "nowhere", 0], "nan"]]},
            r"non_finite\[0\]: the path leads nowhere")  # fmt: skip
    bad.write_text("{")
    with pytest.raises(DesignFileError, match="json: invalid JSON"):
        load_result(bad)


def test_structured_outputs_and_settings(tmp_path) -> None:
    """Torso-angle rows of H, mirrored; design settings files with one-line errors."""
    from generated.biped3d import model

    xi = structured_outputs(model, "R", (("qRHS", "qx"), ("qRHF", "qy")))
    H_R = xi["R"].reshape(model.n_u, model.n_q, order="F")
    H_L = xi["L"].reshape(model.n_u, model.n_q, order="F")
    row = list(model.actuated).index("qRHS")
    assert H_R[row].tolist() == np.eye(model.n_q)[model.coordinates.index("qx")].tolist()
    np.testing.assert_array_equal(H_L, mirror_output_matrix(H_R, model.symmetry, model.B))
    with pytest.raises(SynthesisError, match="'qX' is not an actuated joint"):
        structured_outputs(model, "R", (("qX", "qx"),))
    ctl, obs = settings_for(model)  # the built-in file
    assert dict(ctl.outputs) == {"qRHS": "qx", "qRHF": "qy"} and ctl.kappa == 900.0
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nkappa = -1.0\n")
    with pytest.raises(DesignSettingsError, match=r"bad.toml: controller.kappa: must be > 0"):
        load_settings(bad)
    bad.write_text("[controller]\nkappa = 0.5\n")  # positive, but I <= W <= kappa I is empty
    with pytest.raises(DesignSettingsError, match=r"bad.toml: controller: controller kappa must"):
        load_settings(bad)
    with pytest.raises(InvalidInput, match="controller kappa must be a finite number >= 1"):
        ControllerOptions(method="bounded", kappa=-4.0)
    bad.write_text('[controller]\nmethod = "newton"\n')
    with pytest.raises(DesignSettingsError, match=r"bad.toml: controller: controller method must"):
        load_settings(bad)
    bad.write_text("[controller]\nsettling_time = 0.0\n")
    with pytest.raises(
        DesignSettingsError, match=r"bad.toml: controller.settling_time: must be > 0"
    ):
        load_settings(bad)
    bad.write_text("[controller]\nspeed = 1.0\n")
    with pytest.raises(DesignSettingsError, match="controller.speed: unknown field"):
        load_settings(bad)


def test_screening_finds_the_planted_minimum() -> None:
    """Nelder-Mead on a nonsmooth planted radius with a feedback cap: the capped optimum."""
    basis = np.eye(3)[:, :2]
    target = np.array([0.5, -0.3, 0.0])

    def radius(theta: np.ndarray) -> float:  # max of two cones: not differentiable at 0
        d = theta - target
        return 0.2 + max(abs(d[0] + d[1]), abs(d[0] - d[1]))

    def feedback(theta: np.ndarray) -> float:  # the cap excludes theta[0] > 0.4
        return 1.0 + max(0.0, theta[0] - 0.4) * 10.0

    found = screen_outputs(radius, feedback, np.zeros(3), basis, 1.0, 3, 400, 1.0, 0)
    assert found.radius_start == pytest.approx(1.0)
    assert found.feedback <= 1.0 + 1e-9
    # the capped minimum: theta0 = 0.4, theta1 = -0.3, rho = 0.2 + 0.1
    assert found.radius == pytest.approx(0.3, abs=1e-3)
    assert found.theta[2] == 0.0  # only the basis directions move
    assert len(found.runs) == 3
    # a transient cap |theta1| <= 0.1 as well: the optimum moves to rho = 0.2 + 0.1 + 0.2
    capped = screen_outputs(
        radius, feedback, np.zeros(3), basis, 1.0, 3, 600, 1.0, 0,
        amplification=lambda theta: abs(theta[1]), amplification_cap=0.1,
    )  # fmt: skip
    # Nelder-Mead stalls near this nonsmooth corner (measured 0.526): the cap must bind
    # (nothing below the capped optimum 0.5, the uncapped one being 0.3) and the search
    # must get within 10 % of it
    assert 0.5 - 1e-9 <= capped.radius <= 0.55
    assert abs(capped.theta[1]) <= 0.1 * 1.01 and capped.theta[0] <= 0.4 * 1.01


def test_stored_observers_without_yaw_angles_are_certified() -> None:
    """The stored observers designed without the IMU yaw angles (Remark 9), one per
    measurement set: made for the stored controller, no yaw angle measured; A22
    recomputed here from the loaded gains keeps the yaw column e_yaw (Prop. 1.1) and,
    without the yaw row and column, is certified by the stored W in numpy; the CVODES
    reference agreed; the nonlinear test walked 100 steps from the 90 % start, e1 settled
    and the rest converged by step 10."""
    from generated.biped3d import model
    from synth.analysis.structure import yaw_column_error
    from synth.design.options import MODULO_YAW_SETS, REFERENCE_RTOL
    from synth.design.results import design_path, modulo_yaw_observer_from_result

    orbit = load_orbit(model)
    stored = load_result(design_path(model))
    assert stored.controller is not None
    controller = controller_from_result(stored.controller, orbit)
    assert set(stored.modulo_yaw_observers) == set(MODULO_YAW_SETS)
    yaw = model.coordinates.index("qz")
    for name, part in stored.modulo_yaw_observers.items():
        observer = modulo_yaw_observer_from_result(part, orbit, controller)
        gyro = ("yaw_rate",) if MODULO_YAW_SETS[name] else ()
        assert observer.measurement.components == ("roll", "pitch", *gyro), name
        lin = OrbitLinearization.from_orbit(
            orbit, controller=controller, measurement=observer.measurement,
            tol=DESIGN_COLLOCATION_TOL,
        )  # fmt: skip
        A22 = lin.error_jacobian(observer.gains).A22
        assert yaw_column_error(A22, yaw) <= STORED_YAW_COLUMN_TOL, name
        A = np.delete(np.delete(A22, yaw, 0), yaw, 1)
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        assert rho == pytest.approx(part.spectral_radius_final, rel=STORED_A22_RTOL), name
        assert_certifies(A, np.asarray(part.W), part.certified_rate * (1 + STORED_A22_RTOL),
                         part.kappa)  # fmt: skip
        assert part.certified_rate < 1e-3  # the no-yaw target, OBSERVER_TARGET_NO_YAW
        reference = part.spectral_radius_reference
        assert abs(reference - part.spectral_radius_final) <= REFERENCE_RTOL * reference
        test = part.nonlinear
        assert test is not None and test["passed"], name
        assert [s["velocity_error"] for s in test["starts"]] == [-0.9, 0.9]
        assert test["steps_walked"] == OBSERVER_TEST_STEPS
        assert test["reduction_step5"] <= OBSERVER_REDUCTION
        # modulo yaw: e1 settled at a constant, the rest converged by step 10 (both starts)
        assert test["yaw_drift"] <= NO_YAW_E1_DRIFT and test["error_step10"] <= NO_YAW_ERROR_10


def test_largest_passing_start_bisects_to_the_tolerance(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bisection against a planted threshold: every start up to 0.37 passes, none
    above. The 90 % start is tested first; the bracket [0, 0.9] is halved until it is
    narrower than OBSERVER_START_TOL (7 halvings), and it holds the threshold."""
    import synth.design.observer as observer_module
    from synth.design.observer import largest_passing_start
    from synth.design.options import OBSERVER_START_TOL

    threshold, seen = 0.37, []

    def planted(*args: object, velocity_errors: tuple[float, float], **kwargs: object) -> dict:
        f = velocity_errors[1]
        assert velocity_errors == (-f, f)
        seen.append(f)
        return {"passed": f <= threshold, "velocity_error": f}

    monkeypatch.setattr(observer_module, "estimation_error_test", planted)
    found = largest_passing_start(None, None, "R", np.zeros(2))  # type: ignore[arg-type]
    assert seen[0] == 0.9 and found["tests"] == len(seen) == 8
    assert found["velocity_error"] <= threshold < found["failing"]
    assert found["failing"] - found["velocity_error"] <= OBSERVER_START_TOL
    assert found["check"] == {"passed": True, "velocity_error": found["velocity_error"]}
    seen.clear()
    threshold = 0.95  # the 90 % start passes: no bisection
    found = largest_passing_start(None, None, "R", np.zeros(2))  # type: ignore[arg-type]
    assert found["velocity_error"] == 0.9 and found["failing"] is None and seen == [0.9]
