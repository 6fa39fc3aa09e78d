"""Theorem 1's blocks and their sensitivities from the tabulated orbit.

Modules synth.analysis.linearization, .sensitivity and .structure, against independent
computations.

- compass (passive) and fivelink, biped3d (closed loop, stored orbits): the full-state
  ``P`` agrees with central differences of the event-located nonlinear map
  (``synth.sim.poincare_map.fd_jacobian``, DOP853 at 1e-12); the compass eigenvalues are the
  gait test's.
- the augmented ``A`` (fivelink) agrees with central differences of the augmented
  nonlinear map (plant + observer simulated together); biped3d's with the CVODES route
  of ``synth.analysis.reference`` (a different integrator of the whole 36-state system).
- ``dA11/dxi`` and ``dA22/deta`` agree with central differences of the computed blocks.
- Theorem 1's structure and Proposition 1's yaw column.
"""

from __future__ import annotations

import numpy as np
import pytest

from synth.analysis.kernels import BatchedKernel, CompiledKernel, ReferenceKernel
from synth.analysis.linearization import OrbitLinearization
from synth.analysis.sensitivity import (
    controller_parameter_maps,
    controller_sensitivity,
    observer_gains,
    observer_parameter_maps,
    observer_sensitivity,
)
from synth.analysis.structure import (
    block_independence,
    eigenvalue_union_error,
    lower_left_block,
    spectrum_distance,
    yaw_column_error,
    yaw_dependence,
)
from synth.control.observer import (
    IMU_BODIES,
    MeasurementModel,
    Observer,
    ObserverGains,
    high_gain_L0,
    high_gain_observer,
)
from synth.sim.poincare_map import fd_jacobian, fixed_point
from tests.tolerances import COMPASS_ATOL, COMPASS_EIGENVALUES

#: Collocation tolerance of the tabulations here (bound on the estimated error, relative).
COLLOCATION_TOL = 1e-8
#: Integrator tolerance of the finite-difference route (DOP853, rtol = atol).
SIM_TOL = 1e-12
#: Central-difference steps of the nonlinear map (rad, rad/s). fivelink/compass: the
#: round-off part ~SIM_TOL / step = 1e-7 is relative to O(10) entries. biped3d (|P|
#: ~1e3, rho = 18.5): truncation ~step^2 |P'''| gave 2.7e-5 at 1e-5 and 2.7e-7 at 1e-6.
FD_STEP = 1e-5
FD_STEP_BIPED = 1e-6
#: Issue target for A against central differences of the nonlinear map.
MAP_RTOL = 1e-6
#: Issue target for dA/dxi, dA/deta against central differences of A.
SENSITIVITY_RTOL = 1e-5
#: Central-difference step in the parameters. A11 and A22 are smooth in xi and eta, and
#: round-off in the computed blocks (~1e-13 relative) is what limits small steps: at 1e-4
#: the measured agreement is 3e-9 to 8e-8.
PARAMETER_STEP = 1e-4
#: Proposition 1's yaw columns (issue target), relative to the block's size.
YAW_COLUMN_TOL = 1e-10
#: The batched and compiled kernels against the reference kernel (``ReferenceKernel``) on
#: the same tables: the same discrete scheme solved by other factorizations, associations
#: and another basis of each slow chart, so they agree to round-off relative to the
#: largest entry. The products cancel: on fivelink |D Pi| |Phi| / |A| = 168 * 283 / 3.7
#: ~ 1.3e4, so round-off of either kernel reaches ~1.3e4 eps = 2.9e-12 (a bound that
#: does not depend on the BLAS build); measured up to 9.1e-13 (fivelink, numpy kernel)
#: and 8.5e-13 (biped3d, compiled kernel).
KERNEL_RTOL = 3e-12
#: The same for dA11/dxi: a difference of products with |A11| ~ 1e3 (rho 15.6) in
#: which the charts are held, relative to max |dA11/dxi| (measured 3.4e-12 on biped3d).
KERNEL_SENSITIVITY_RTOL = 1e-11
#: dPhi11(T)/dH itself (all n_u n_q directions, before the charts and domains): ~3,000
#: pieces a domain whose edge pieces nearly cancel in pairs, relative to max |dPhi11/dH|
#: ~ 2e2. The three kernels' sums differ pairwise by up to 2.2e-11 on biped3d (the
#: compiled one merges the pairs first); the contracted dA11/dxi agree to 3e-12.
DPHI_RTOL = 5e-11
#: Repeatability of the CVODES route (reltol = abstol = 1e-12, accuracy ~4e-10 on Phi)
#: between runs whose other blocks differ.
CVODES_REPEAT_RTOL = 1e-8
#: The compiled orbit terms against the same SX graph in CasADi's virtual machine: the
#: same IEEE operations (no fast-math), so round-off only, relative to each output's size.
COMPILED_TERMS_RTOL = 1e-12
#: theta of the normal equations vs the SVD least squares for O(1) parameters under
#: signed-permutation maps (Gram matrix 2 I): round-off.
PARAMETER_FIT_ATOL = 1e-14


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _closed_loop_fd(orbit, step: float) -> np.ndarray:
    ctl = orbit.controller
    return fd_jacobian(ctl.model, ctl, orbit.domain, orbit.x0, step, rtol=SIM_TOL, atol=SIM_TOL)


# ---------------------------------------------------------------- compass
def test_compass_passive_jacobian() -> None:
    from generated.compass import model

    domain = model.domains[0]
    guess = np.array([0.27, -0.54, -1.1, 0.7])
    fp = fixed_point(model, None, domain, guess, rtol=SIM_TOL, atol=SIM_TOL)
    lin = OrbitLinearization.prepare(model, None, domain, fp.x, (fp.period,), tol=COLLOCATION_TOL)
    result = lin.state_jacobian()
    assert _rel(result.P, fp.jacobian) <= MAP_RTOL
    assert spectrum_distance(result.eigenvalues, np.array(COMPASS_EIGENVALUES)) <= COMPASS_ATOL
    assert lin.tables[0].guard_end <= 1e-10  # the stored period lands on the guard


def test_misuse_is_named_in_one_line() -> None:
    """Wrong step-time count, no controller, no measurement model: clear ValueErrors."""
    from generated.compass import model

    x = np.array([0.271, -0.542, -1.092, 0.715])
    domain = model.domains[0]
    with pytest.raises(ValueError, match=r"^compass: need 1 step times for \('\w+',\)$"):
        OrbitLinearization.prepare(model, None, domain, x, (0.73, 0.73))
    lin = OrbitLinearization.prepare(model, None, domain, x, (0.73,), steps=16)
    with pytest.raises(ValueError, match="^compass: a passive model has no controller"):
        controller_sensitivity(lin)
    with pytest.raises(ValueError, match="^compass: the orbit was tabulated without a measurement"):
        observer_sensitivity(lin, ObserverGains({}, {}))
    with pytest.raises(ValueError, match="^compass: prepared without a measurement model"):
        lin.error_jacobian(ObserverGains.uniform(np.zeros((4, 1)), 1.0, model.domains))
    with pytest.raises(ValueError, match=r"^compass: CompiledKernel\(\) does not serve"):
        lin.with_kernel(CompiledKernel())  # a passive loop has no compiled kernel


def test_parameter_fit_normal_equations_and_fallback() -> None:
    """theta from the normal equations (well-conditioned maps) equals the SVD least squares;
    a singular Gram matrix (a parameter no map reads) falls back to the SVD."""
    from synth.analysis.kernels.batched import normal_equations

    rng = np.random.default_rng(11)
    maps = {"a": np.eye(6), "b": rng.permutation(np.eye(6)) * rng.choice([-1.0, 1.0], 6)}
    theta = rng.normal(size=6)
    Pi = np.vstack(list(maps.values()))
    p = Pi @ theta
    assert normal_equations(Pi, p) is not None
    for kernel in (BatchedKernel(), ReferenceKernel()):
        np.testing.assert_allclose(kernel.least_squares(Pi, p), theta, atol=PARAMETER_FIT_ATOL)
    deficient = np.hstack([Pi, np.zeros((12, 1))])
    assert normal_equations(deficient, p) is None
    fit = BatchedKernel().least_squares(deficient, p)
    np.testing.assert_allclose(fit, np.append(theta, 0.0), atol=PARAMETER_FIT_ATOL)


# ---------------------------------------------------------------- fivelink
@pytest.fixture(scope="module")
def fivelink() -> tuple:
    from generated.fivelink import model
    from synth.gaits.orbit import load_orbit

    orbit = load_orbit(model)
    # every link's pitch: C = dh/dq is invertible; error poles at -40 rad/s (a stable
    # observer: with an unstable one the map's curvature swamps central differences)
    measurement = MeasurementModel(model.bodies, ("pitch",))
    observer = high_gain_observer(orbit.controller, measurement, orbit.x0[: model.n_q], 40.0)
    gains = observer.gains
    lin = OrbitLinearization.from_orbit(
        orbit, measurement=measurement, gains=gains, tol=COLLOCATION_TOL
    )
    return model, orbit, observer, gains, lin


def test_compiled_orbit_terms_equal_the_sx_graph(fivelink: tuple) -> None:
    from synth.analysis.orbit_terms import compiled_orbit_terms, orbit_terms_function

    model, orbit, *_ = fivelink
    domain = orbit.domain
    K = orbit.controller.curves[domain].coefficients.shape[1]
    args = orbit.controller.parameter_arguments(domain)[1:]  # C, range, gains, p
    rng = np.random.default_rng(5)
    x = orbit.x0 + 0.1 * rng.standard_normal(model.n_x)
    v, u = rng.standard_normal(model.n_q), rng.standard_normal(model.n_u)
    ours = compiled_orbit_terms(model, {domain: K})[domain](x, v, u, *args)
    ref = orbit_terms_function(model, domain, K)(x, v, u, *args)
    assert len(ours) == len(ref) == 7
    for a, b in zip(ours, ref, strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert np.max(np.abs(a - b)) <= COMPILED_TERMS_RTOL * max(np.max(np.abs(b)), 1.0)


def test_fivelink_state_jacobian_matches_fd(fivelink: tuple) -> None:
    model, orbit, _, _, lin = fivelink
    result = lin.state_jacobian(estimate_error=True)
    assert _rel(result.P, _closed_loop_fd(orbit, FD_STEP)) <= MAP_RTOL
    assert result.error_estimate <= COLLOCATION_TOL
    assert max(t.residual for t in lin.tables) <= 1e-8  # the orbit is exact (rad/s^2)


def test_fivelink_augmented_jacobian_matches_fd(fivelink: tuple) -> None:
    """A in (x, e) vs central differences of the map of (x, x_hat), transformed."""
    from synth.sim.poincare_map import fd_jacobian as fd

    model, orbit, observer, gains, lin = fivelink
    n = model.n_x
    x_aug = np.concatenate([orbit.x0, orbit.x0])
    fd_aug = fd(model, observer, orbit.domain, x_aug, FD_STEP, rtol=SIM_TOL, atol=SIM_TOL)
    T = np.block([[np.eye(n), np.zeros((n, n))], [np.eye(n), -np.eye(n)]])  # (x, e) = T (x, x^)
    fd_xe = T @ fd_aug @ np.linalg.inv(T)
    result = lin.augmented_jacobian(gains)
    assert _rel(result.A, fd_xe) <= MAP_RTOL
    # the augmented scheme's diagonal blocks are those of the separate schemes
    assert _rel(result.A[:n, :n], lin.state_jacobian().P) <= 1e-12
    assert _rel(result.A22, lin.error_jacobian(gains).A22) <= 1e-12
    assert eigenvalue_union_error(result.A_reduced, result.A11, result.A22) <= 1e-8


def test_fivelink_controller_sensitivity_vanishes(fivelink: tuple) -> None:
    """One degree of underactuation: every change of H recombines the same outputs."""
    _, _, _, _, lin = fivelink
    sens = controller_sensitivity(lin)
    assert sens.derivatives.shape == (20, 9, 9)
    assert np.max(np.abs(sens.derivatives)) <= 1e-8 * np.max(np.abs(sens.value))
    # independently: a finite, random change of every entry of H leaves A11 unchanged (the
    # same loop), while the tables' own computation of A11 is far from zero
    rng = np.random.default_rng(5)
    xi = {d: v + 0.2 * rng.normal(size=v.shape) for d, v in lin.controller.xi.items()}
    charts = lin.charts()
    assert _rel(lin.state_jacobian(xi, charts=charts).A11, sens.value) <= 1e-9
    assert np.max(np.abs(sens.value)) > 0.1


def test_controller_sensitivity_with_an_unread_parameter(fivelink: tuple) -> None:
    """Maps with a parameter no domain reads (a singular Gram matrix) still fit the
    controller's xi: the minimum-norm theta, the same A11, no derivative along it."""
    model, _, _, _, lin = fivelink
    maps = controller_parameter_maps(model)
    plain = controller_sensitivity(lin, maps=maps)
    padded = {d: np.hstack([Pi, np.zeros((Pi.shape[0], 1))]) for d, Pi in maps.items()}
    sens = controller_sensitivity(lin, maps=padded)
    np.testing.assert_allclose(
        sens.parameters, np.append(plain.parameters, 0.0), atol=PARAMETER_FIT_ATOL
    )
    np.testing.assert_array_equal(sens.value, plain.value)
    assert sens.derivatives.shape == (plain.derivatives.shape[0] + 1, 9, 9)
    assert np.all(sens.derivatives[-1] == 0.0)


def test_theorem1_structure_on_the_cvodes_route(fivelink: tuple) -> None:
    """The whole augmented system integrated by CVODES keeps Theorem 1's structure."""
    from synth.analysis.reference import output_feedback_jacobian

    model, orbit, observer, gains, lin = fivelink
    n = model.n_x
    rng = np.random.default_rng(7)

    def compute(xi, g):
        obs = observer.with_controller(orbit.controller.with_parameters(xi=xi)).with_gains(g)
        return output_feedback_jacobian(
            model, obs, orbit.domain, orbit.x0, step_times=(orbit.step_time,)
        ).A

    xi = orbit.controller.xi
    xi_other = {d: xi[d] + 0.05 * rng.normal(size=xi[d].shape) for d in xi}
    gains_other = ObserverGains(gains.L0, {d: e / 1.3 for d, e in gains.eps.items()})
    report = block_independence(compute, n, xi, gains, xi_other, gains_other)
    # CVODES picks its steps from the whole augmented state, so a change in L moves the
    # A11 block by its integration error (~1e-10 at 1e-12), not more
    assert report.A11_vs_eta <= CVODES_REPEAT_RTOL
    assert report.A22_vs_xi <= CVODES_REPEAT_RTOL
    assert report.A22_vs_eta >= 1e-3  # the changes were real
    A = compute(xi, gains)
    assert lower_left_block(A, n) <= 1e-12
    # and the collocation route agrees with it
    assert _rel(lin.augmented_jacobian(gains).A, A) <= 1e-7


# ---------------------------------------------------------------- biped3d
@pytest.fixture(scope="module")
def biped3d() -> tuple:
    from generated.biped3d import model
    from synth.gaits.orbit import load_orbit

    orbit = load_orbit(model)
    measurement = MeasurementModel(IMU_BODIES)
    seed = high_gain_observer(orbit.controller, measurement, orbit.x0[: model.n_q], 40.0)
    maps = observer_parameter_maps(model, measurement)
    gains = observer_gains(seed.gains.eta(orbit.domain), maps, model.n_x, measurement.size)
    lin = OrbitLinearization.from_orbit(
        orbit, measurement=measurement, gains=gains, tol=COLLOCATION_TOL
    )
    return model, orbit, lin, gains, maps


def test_biped3d_state_jacobian_matches_fd(biped3d: tuple) -> None:
    model, orbit, lin, *_ = biped3d
    result = lin.state_jacobian()
    assert result.A11.shape == (17, 17)
    assert _rel(result.P, _closed_loop_fd(orbit, FD_STEP_BIPED)) <= MAP_RTOL
    # the unstable orbit of the initial controller (H = B^T), with the yaw-free phasing
    # variable: rho = 18.733 (this value is also printed by `synth orbit biped3d`)
    assert result.spectral_radius == pytest.approx(18.733, abs=1e-3)


def test_biped3d_augmented_matches_cvodes(biped3d: tuple) -> None:
    """Both diagonal blocks and the coupling vs the CVODES route (interpreted field)."""
    from synth.analysis.reference import output_feedback_jacobian

    model, orbit, lin, gains, _ = biped3d
    observer = Observer(orbit.controller, lin.measurement, gains)
    ref = output_feedback_jacobian(
        model, observer, orbit.domain, orbit.x0, step_times=orbit.step_times
    )
    ours = lin.augmented_jacobian(gains)
    assert _rel(ours.A11, ref.A11) <= 1e-8
    assert _rel(ours.A22, ref.A22) <= 1e-8
    assert _rel(ours.A, ref.A) <= 1e-6
    assert eigenvalue_union_error(ours.A_reduced, ours.A11, ours.A22) <= 1e-8


def test_biped3d_controller_sensitivity(biped3d: tuple) -> None:
    _, _, lin, *_ = biped3d
    sens = controller_sensitivity(lin)
    assert sens.derivatives.shape == (54, 17, 17)
    charts = lin.charts()
    theta = sens.parameters

    def A11(t: np.ndarray) -> np.ndarray:
        return lin.state_jacobian({d: sens.maps[d] @ t for d in sens.maps}, charts=charts).A11

    rng = np.random.default_rng(11)
    # H0 = B^T: its unactuated columns (qz, qy, qx: xi indices 0..17) change the loop
    for k in rng.choice(18, 5, replace=False):
        d = np.zeros_like(theta)
        d[k] = PARAMETER_STEP
        fd = (A11(theta + d) - A11(theta - d)) / (2 * PARAMETER_STEP)
        scale = np.max(np.abs(sens.derivatives[k]))
        assert np.max(np.abs(fd - sens.derivatives[k])) <= SENSITIVITY_RTOL * scale
    # ... its actuated columns only recombine the same outputs (H -> T H): A11 is
    # constant along them, also for finite changes
    k = int(rng.integers(18, 54))
    d = np.zeros_like(theta)
    d[k] = 0.1
    assert _rel(A11(theta + d), sens.value) <= 1e-9
    assert np.max(np.abs(sens.derivatives[18:])) <= 1e-9 * np.max(np.abs(sens.derivatives))
    # first order (eq. 35) along a random direction
    step = 1e-3 * rng.normal(size=theta.shape)
    assert _rel(sens.first_order(step), A11(theta + step)) <= 1e-4


def test_biped3d_observer_sensitivity(biped3d: tuple) -> None:
    model, _, lin, gains, maps = biped3d
    sens = observer_sensitivity(lin, gains, maps)
    assert sens.derivatives.shape == (271, 18, 18)
    n, zeta = model.n_x, lin.measurement.size

    def A22(eta: np.ndarray) -> np.ndarray:
        return lin.error_jacobian(observer_gains(eta, maps, n, zeta)).A22

    eta = sens.parameters
    # eta maps back to the gains it was fitted to (the parameterization round trip)
    back = observer_gains(eta, maps, n, zeta)
    for d in model.domains:
        np.testing.assert_allclose(back.L(d), gains.L(d), rtol=1e-12, atol=0)
    # the same L0 in both domains is not a mirrored pair: refused, not misdifferentiated
    same = high_gain_observer(lin.controller, lin.measurement, lin.x0[: model.n_q], 40.0)
    with pytest.raises(ValueError, match="^biped3d: the observer gains .* not one parameter"):
        observer_sensitivity(lin, same.gains, maps)
    rng = np.random.default_rng(13)
    for k in (*rng.choice(270, 5, replace=False), 270):
        step = PARAMETER_STEP * max(1.0, abs(eta[k]))
        d = np.zeros_like(eta)
        d[k] = step
        fd = (A22(eta + d) - A22(eta - d)) / (2 * step)
        assert np.max(np.abs(fd - sens.derivatives[k])) <= SENSITIVITY_RTOL * np.max(
            np.abs(sens.derivatives[k])
        )


def test_proposition1_yaw_columns(biped3d: tuple) -> None:
    """Proposition 1 on biped3d: the phasing variable is measured in the heading frame, so
    with H's yaw column zero (xi0 = actuated joints) Gamma does not depend on the yaw and
    A11's yaw column is e_yaw; with roll and pitch only (10 outputs) so is A22's, and so
    it stays with each body's gyro rate about the world vertical added (15 outputs)."""
    model, orbit, lin, *_ = biped3d
    yaw = model.coordinates.index("qz")
    assert lin.section.dependent != yaw  # the yaw keeps its index in the section chart
    H0 = model.B.T
    assert all(np.all(lin.H(None, d)[:, yaw] == 0.0) for d in model.domains)
    for tab in lin.tables:  # dtau/dq_yaw along the orbit, at every stage state
        dtau = np.array([model.phase_terms(tab.domain, x)[1].ravel() for x in tab.x[:, 0]])
        assert np.max(np.abs(dtau[:, yaw])) <= 1e-12 * np.max(np.abs(dtau))
    assert np.array_equal(lin.H(None, model.domains[0]), H0)
    assert yaw_column_error(lin.state_jacobian().A11, yaw) <= YAW_COLUMN_TOL
    for components in (("roll", "pitch"), ("roll", "pitch", "yaw_rate")):
        measurement = MeasurementModel(IMU_BODIES, components)
        yaw_free = OrbitLinearization.from_orbit(orbit, measurement=measurement, steps=lin.steps)
        C = measurement.directions(model, orbit.x0[: model.n_q])
        # yaw is unobservable: observe the rest at 40 rad/s (a gyro's rate: the velocities)
        L0 = high_gain_L0(C, 40.0, measurement.rate_channels)
        A22 = yaw_free.error_jacobian(ObserverGains.uniform(L0, 1.0, model.domains)).A22
        assert yaw_column_error(A22, yaw) <= YAW_COLUMN_TOL, components
        dependence = yaw_dependence(yaw_free, yaw=yaw)
        assert dependence["F_x"] <= 1e-14 and dependence["D"] <= 1e-14
        assert dependence["C"] <= 1e-14, components  # h (the gyro too) is yaw-free
        assert dependence["K"] <= YAW_COLUMN_TOL  # the feedback du/dx has no yaw column either


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_batched_kernels_equal_the_reference(name: str, request: pytest.FixtureRequest) -> None:
    """A, A11, A22 and the sensitivities of the default (compiled) and the batched numpy
    kernels equal the reference kernel's on the same tables."""
    fixture = request.getfixturevalue(name)
    lin = fixture[-1] if name == "fivelink" else fixture[2]
    gains = fixture[3]
    assert isinstance(lin.kernel, CompiledKernel)  # a configuration measurement
    ref = lin.with_kernel(ReferenceKernel())
    old = ref.augmented_jacobian(gains)
    scale = np.max(np.abs(old.A))
    d_old = controller_sensitivity(ref)
    local_old = ref.local_errors(None, gains)
    for kernel in (lin.kernel, BatchedKernel()):
        ours = lin.with_kernel(kernel)
        new = ours.augmented_jacobian(gains)
        assert np.max(np.abs(new.A - old.A)) <= KERNEL_RTOL * scale
        assert _rel(new.A11, old.A11) <= KERNEL_RTOL
        assert _rel(new.A22, old.A22) <= KERNEL_RTOL
        assert _rel(ours.state_jacobian().P, ref.state_jacobian().P) <= KERNEL_RTOL
        a22 = ours.error_jacobian(gains)
        assert _rel(a22.A22, ref.error_jacobian(gains).A22) <= KERNEL_RTOL
        d_new = controller_sensitivity(ours)
        assert _rel(d_new.value, d_old.value) <= KERNEL_RTOL
        if name == "biped3d":  # fivelink's dA11/dxi vanishes (a gauge): nothing to compare
            assert _rel(d_new.derivatives, d_old.derivatives) <= KERNEL_SENSITIVITY_RTOL
            maps = fixture[4]
            e_new = observer_sensitivity(ours, gains, maps)
            e_old = observer_sensitivity(ref, gains, maps)
            assert _rel(e_new.derivatives, e_old.derivatives) <= KERNEL_RTOL
        # the local error shares that choose the mesh agree as well (they are already
        # relative to max |X|; each is a difference of one pair and its coarse step)
        local_new = ours.local_errors(None, gains)
        for d in lin.domains:
            assert np.max(np.abs(local_new[d] - local_old[d])) <= KERNEL_RTOL


def test_compiled_augmented_kernel_equals_the_batched_one(biped3d: tuple) -> None:
    """One C call per domain (synth.analysis.compiled) gives the numpy batched kernel's
    Phi_a, the controller block's steps and derivative pieces, and the observer's
    reduced stage solve; it serves configuration measurements
    only (J22 of second-order form). Its adjoint weights are checked through dA22 in
    test_batched_kernels_equal_the_reference."""
    from dataclasses import replace

    from synth.analysis import collocation, compiled
    from synth.analysis.kernels import CHART_MAX_COND

    model, _, lin, gains, *_ = biped3d
    for tab in lin.tables:
        assert compiled.applies(model, tab)
        H, L = lin.H(None, tab.domain), gains.L(tab.domain)
        Phi, bound = compiled.augmented_factor(model, tab, H, L)
        batched = BatchedKernel().augmented_factor(model, tab, H, L)
        assert np.max(np.abs(Phi - batched)) <= KERNEL_RTOL * np.max(np.abs(batched))
        assert 1.0 <= bound < CHART_MAX_COND
        # the controller block alone and the pieces of its derivative
        steps = compiled.state_steps(model, tab, H)
        st = BatchedKernel().state_factors(model, tab, H)
        x = st.extra
        assert st.slow is not None and st.slow.stage_matrix is not None
        pairs = [
            (steps.R, st.R), (steps.J, st.J), (steps.K, st.K), (steps.E, x["E"]),
            (steps.V, x["basis"]), (steps.X_inv, x["X_inv"]), (steps.Xr_inv, x["Xr_inv"]),
            (steps.Oq, x["Oq"]), (steps.C, x["C"]), (steps.Z21, x["Z21"]),
            (steps.Z_slow, st.slow.Z), (steps.R_slow, st.slow.R),
            (steps.S, st.slow.stage_matrix),
        ]  # fmt: skip
        # the pieces differ (merged at the edges); their sum dPhi11/dH may not
        derivative = [
            np.einsum("cia,cbj->iabj", *kernel.state_derivative(model, tab, st))
            for kernel in (CompiledKernel(), BatchedKernel())
        ]
        for a, b in pairs:
            assert a.shape == b.shape
            assert np.max(np.abs(a - b)) <= KERNEL_RTOL * np.max(np.abs(b))
        scale = np.max(np.abs(derivative[1]))
        assert np.max(np.abs(derivative[0] - derivative[1])) <= DPHI_RTOL * scale
        J, prop = compiled.observer_propagators(model, tab, L)  # the observer alone
        reduced = collocation.second_order_propagators(J, tab.edges, model.n_q)
        for a, b in ((prop.Z, reduced.Z), (prop.R, reduced.R)):
            assert np.max(np.abs(a - b)) <= KERNEL_RTOL * np.max(np.abs(b))
    # a rate measurement (J_qv = I - L C_v) is not of second-order form: not served
    rate = []
    for tab in lin.tables:
        velocity = tab.C.copy()
        velocity[..., model.n_q] = 1.0
        rate.append(replace(tab, C=velocity))
        assert not compiled.applies(model, rate[-1])
    with pytest.raises(ValueError, match=r"^biped3d: CompiledKernel\(\) does not serve"):
        replace(lin, tables=tuple(rate)).with_kernel(CompiledKernel())
