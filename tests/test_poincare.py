"""Analytic Poincare-map Jacobians (variational equations + saltation) vs finite differences.

fivelink (closed loop, stored orbit): the full-state ``P`` of ``synth.analysis.reference`` agrees
with central differences of the event-located nonlinear map (``synth.sim.poincare_map.
fd_jacobian``, closed-loop field, DOP853 at 1e-12), and the eigenvalues of ``A11`` with
those of the FD reduced Jacobian. compass (passive, ``f = model.dynamics``): the same
against ``fixed_point``'s FD Jacobians, and the eigenvalues of the stable 3 deg gait of
tests/test_compass_gait.py (Goswami et al. 1998 reference there).
"""

from __future__ import annotations

import numpy as np
import pytest

from synth.analysis.reference import output_feedback_jacobian, state_feedback_jacobian
from synth.analysis.structure import spectrum_distance
from synth.sim.poincare_map import fd_jacobian, fixed_point
from tests.tolerances import COMPASS_ATOL, COMPASS_EIGENVALUES

#: Central-difference step (rad, rad/s). With DOP853 at 1e-12 the map's integration
#: error ~1e-12 gives a round-off part ~1e-12 / FD_EPS = 1e-7 and a truncation part
#: ~FD_EPS^2 |P'''| ~ 1e-9; measured max |P_fd - P| / max |P| = 3.7e-9 on fivelink.
FD_EPS = 1e-5
#: Integrator tolerances of the FD route (the simulator's tightest sensible setting).
SIM_TOL = 1e-12
#: Agreement of P with the FD Jacobian, relative to max |P|: the FD error above (~1e-8)
#: plus the variational integration error (~1e-10); 1e-6 leaves two orders of margin.
JACOBIAN_RTOL = 1e-6
#: Eigenvalues of A11 vs the FD reduced Jacobian: perturbation of the eigenvalues by the
#: ~1e-8 Jacobian error (well separated, non-defective dominant ones), with margin.
EIGENVALUE_ATOL = 1e-6
#: The near-zero eigenvalues of the fivelink closed loop (the HZD collapses n_x - 2
#: directions) are ill conditioned; only those above this modulus are compared.
EIGENVALUE_FLOOR = 1e-3


def _sorted(values: np.ndarray) -> np.ndarray:
    return values[np.argsort(-np.abs(values), kind="stable")]


@pytest.fixture(scope="module")
def fivelink() -> tuple:
    from generated.fivelink import model
    from synth.gaits.orbit import load_orbit

    orbit = load_orbit(model)
    ctl = orbit.controller
    analytic = state_feedback_jacobian(model, ctl, orbit.domain, orbit.x0)
    fd = fd_jacobian(model, ctl, orbit.domain, orbit.x0, FD_EPS, rtol=SIM_TOL, atol=SIM_TOL)
    return model, orbit, analytic, fd


def test_fivelink_full_jacobian_matches_fd(fivelink: tuple) -> None:
    _, orbit, analytic, fd = fivelink
    scale = np.max(np.abs(analytic.P))
    assert np.max(np.abs(fd - analytic.P)) <= JACOBIAN_RTOL * scale
    # the variational integration ends on the event-located pre-impact state
    assert analytic.end_error <= 1e-8
    assert abs(analytic.step_times[0] - orbit.step_time) <= 1e-9
    # the flow direction is in the kernel of DP (later start, same impact)
    f0 = orbit.controller.rhs(orbit.domain, orbit.x0)
    assert np.max(np.abs(analytic.P @ f0)) <= JACOBIAN_RTOL * scale * np.max(np.abs(f0))


def test_fivelink_eigenvalues_match_fd(fivelink: tuple) -> None:
    _, orbit, analytic, fd = fivelink
    sec = analytic.section
    reduced = np.delete(fd, sec.dependent, axis=0) @ sec.tangent(orbit.x0)
    lam_fd = _sorted(np.linalg.eigvals(reduced))
    big = analytic.eigenvalues[np.abs(analytic.eigenvalues) > EIGENVALUE_FLOOR]
    big_fd = lam_fd[np.abs(lam_fd) > EIGENVALUE_FLOOR]
    assert big.size == big_fd.size >= 1
    assert spectrum_distance(big, big_fd) <= EIGENVALUE_ATOL
    assert analytic.spectral_radius < 1.0  # the stored orbit is stable


def test_compass_passive_jacobian() -> None:
    from generated.compass import model

    domain = model.domains[0]
    guess = np.array([0.27, -0.54, -1.1, 0.7])
    fp = fixed_point(model, None, domain, guess, rtol=SIM_TOL, atol=SIM_TOL)
    analytic = state_feedback_jacobian(model, None, domain, fp.x)
    scale = np.max(np.abs(analytic.P))
    assert np.max(np.abs(fp.jacobian - analytic.P)) <= JACOBIAN_RTOL * scale
    assert spectrum_distance(analytic.eigenvalues, fp.reduced_eigenvalues) <= EIGENVALUE_ATOL
    assert spectrum_distance(analytic.eigenvalues, np.array(COMPASS_EIGENVALUES)) <= COMPASS_ATOL
    assert analytic.spectral_radius < 1.0


def test_output_feedback_block_structure(fivelink: tuple) -> None:
    """Theorem 1: A = [[A11, A12], [0, A22]]; the A11 block equals the state feedback's."""
    from synth.control.observer import MeasurementModel, Observer, ObserverGains

    model, orbit, analytic, _ = fivelink
    measurement = MeasurementModel(model.bodies[:2], ("pitch",))
    rng = np.random.default_rng(20261212)
    L0 = {d: rng.normal(size=(model.n_x, measurement.size)) for d in model.domains}
    gains = ObserverGains(L0, {d: 0.5 for d in model.domains})
    observer = Observer(orbit.controller, measurement, gains)
    result = output_feedback_jacobian(model, observer, orbit.domain, orbit.x0)
    n = model.n_x
    scale = np.max(np.abs(result.A))
    assert np.max(np.abs(result.A[n:, :n])) <= 1e-12 * scale
    np.testing.assert_allclose(result.A[:n, :n], analytic.P, rtol=0, atol=1e-8 * scale)
    eig = np.linalg.eigvals(result.A_reduced)
    both = np.concatenate([result.state.eigenvalues, result.error.eigenvalues])
    assert spectrum_distance(eig, both) <= 1e-6 * max(1.0, float(np.max(np.abs(both))))
    # the compiled route with the stored step time gives the same A (~1e-11 measured)
    fast = output_feedback_jacobian(
        model, observer, orbit.domain, orbit.x0, compiled=True, step_times=(orbit.step_time,)
    )
    assert np.max(np.abs(fast.A - result.A)) <= 1e-8 * scale


def test_fivelink_compiled_with_stored_step_time(fivelink: tuple) -> None:
    """Compiled field (C, first use ~3 s) + the orbit's T_v (no nominal simulation)."""
    model, orbit, analytic, _ = fivelink
    fast = state_feedback_jacobian(
        model,
        orbit.controller,
        orbit.domain,
        orbit.x0,
        compiled=True,
        step_times=(orbit.step_time,) * len(analytic.domains),
    )
    scale = np.max(np.abs(analytic.P))
    # both integrations are accurate to ~1e-10; the start states differ by ~1e-12
    assert np.max(np.abs(fast.P - analytic.P)) <= 1e-8 * scale
    assert fast.end_error <= 1e-9  # |s(x(T))| in m: the stored T lands on the guard
