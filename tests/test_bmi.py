"""BMI synthesis engine on planted problems, checked in numpy independently of the engine.

Planted family: ``A(theta) = A0 + sum theta_k dA_k`` with ``A0 = S - sum Delta*_k dA_k``
and ``S`` Schur, so ``theta = Delta*`` stabilizes ``A0``. Certificates are recomputed
here from the returned ``Delta`` and ``W`` (eigenvalues, LMI eigenvalues), not read off
the result objects.
"""

from __future__ import annotations

import numpy as np
import pytest

from synth.errors import BMIInfeasible, SynthesisError
from synth.synthesis import (
    bmi_step,
    certify,
    check_step,
    fit_lyapunov_W,
    hull_distance,
    iterate,
    lyapunov_rate,
    sensitivity_basis,
)
from synth.synthesis.bmi import LMI_CHECK_MARGIN, lmi_matrix, step_problem
from tests.tolerances import BMI_GAUGE_ATOL, BMI_HULL_ATOL, BMI_LINEAR_ATOL

SEED = 20240611
TARGET = 0.9


def rho(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def planted(n: int, p: int, seed: int, rho_S: float = 0.5, scale: float = 1.0):
    """(A0, dA, Delta*) with A0 + sum Delta*_k dA_k = S, rho(S) = rho_S."""
    rng = np.random.default_rng(seed)
    S = rng.standard_normal((n, n))
    S *= rho_S / rho(S)
    dA = rng.standard_normal((p, n, n)) / np.sqrt(n)
    d_star = rng.standard_normal(p)
    d_star *= scale / np.linalg.norm(d_star)
    A0 = S - np.tensordot(d_star, dA, axes=1)
    return A0, dA, d_star


def affine(A0: np.ndarray, dA: np.ndarray):
    """(jacobian, sensitivities) callables of the exactly affine family."""
    return (lambda th: A0 + np.tensordot(th, dA, axes=1)), (lambda th: dA)


def assert_step_certificate(A0: np.ndarray, dA: np.ndarray, step) -> None:
    """Recompute the step's LMI in numpy from (Delta, W, level)."""
    A_bar = A0 + np.tensordot(step.delta, dA, axes=1)
    assert np.linalg.eigvalsh(step.W)[0] > 0
    c = 1 - step.gamma if step.mode == "gamma" else step.beta**2
    AW = A_bar @ step.W
    lmi = np.block([[step.W, AW], [AW.T, c * step.W]])
    assert np.linalg.eigvalsh(lmi)[0] >= LMI_CHECK_MARGIN
    assert step.delta_bound >= step.delta @ step.delta - BMI_LINEAR_ATOL
    assert rho(A_bar) == pytest.approx(step.predicted_radius, rel=1e-12)


def test_planted_affine_family_reaches_schur() -> None:
    A0, dA, _ = planted(6, 4, SEED, scale=1.5)
    assert rho(A0) > 1.5  # strongly unstable start

    lines: list[str] = []
    result = iterate(
        np.zeros(4),
        *affine(A0, dA),
        TARGET,
        20,
        trust_radius=0.5,
        progress=lambda rec: lines.append(rec.line()),
    )
    assert result.converged, result.reason
    A_final = A0 + np.tensordot(result.theta, dA, axes=1)
    assert rho(A_final) <= TARGET
    assert result.radius == pytest.approx(rho(A_final), rel=1e-12)
    assert len(lines) == len(result.history) and all("\n" not in s for s in lines)
    assert {rec.mode for rec in result.history} <= {"beta", "gamma"}
    # Every accepted step's LMI, rechecked from its Delta and W.
    theta = np.zeros(4)
    for step in result.steps:
        assert_step_certificate(A0 + np.tensordot(theta, dA, axes=1), dA, step)
        theta = theta + step.delta
    np.testing.assert_allclose(theta, result.theta, rtol=0, atol=1e-14)
    # Direct Lyapunov certificate of the true final A with the last W, recomputed here.
    assert result.W is not None
    L = np.linalg.cholesky(result.W)
    rate = np.linalg.norm(np.linalg.solve(L, A_final @ L), 2)
    cert = certify(A_final, result.approximations, result.W)
    assert cert.stable == (rate < 1)
    assert cert.lyapunov_rate == pytest.approx(rate, rel=1e-10)
    assert cert.spectral_radius <= cert.lyapunov_rate + 1e-12


def test_strongly_unstable_start_begins_in_beta_mode() -> None:
    A0, dA, _ = planted(5, 3, SEED + 1, scale=3.0)
    step = bmi_step(A0, dA, trust_radius=0.3)
    assert step.mode == "beta" and step.gamma is None and step.beta is not None
    assert step.predicted_radius <= step.beta
    assert_step_certificate(A0, dA, step)
    with pytest.raises(BMIInfeasible, match="gamma SDP") as info:
        bmi_step(A0, dA, trust_radius=0.3, mode="gamma")
    assert "\n" not in str(info.value)


def test_vanishing_sensitivities_raise_one_line() -> None:
    A0 = np.diag([2.0, 0.5, -0.3])
    with pytest.raises(BMIInfeasible, match="sensitivities vanish") as info:
        bmi_step(A0, np.zeros((4, 3, 3)), trust_radius=1.0)
    assert "\n" not in str(info.value)
    with pytest.raises(BMIInfeasible, match="sensitivities vanish"):
        iterate(np.zeros(4), lambda th: A0, lambda th: np.full((4, 3, 3), 1e-300), TARGET, 5)


@pytest.mark.parametrize("mode", ["beta", "gamma"])
@pytest.mark.parametrize("m", [0, 2])
def test_step_problems_are_dpp(mode: str, m: int) -> None:
    sp = step_problem(4, 3, m, mode)  # type: ignore[arg-type]
    assert sp.problem.is_dpp()
    assert step_problem(4, 3, m, mode) is sp  # built once, re-solved from parameters


def test_gauge_basis_removes_null_directions() -> None:
    A0, dA4, _ = planted(5, 4, SEED + 2, scale=1.0)
    rng = np.random.default_rng(SEED + 2)
    T = rng.standard_normal((4, 6))  # 6 parameters acting through a rank-4 map
    dA = np.tensordot(T.T, dA4, axes=1)
    N = sensitivity_basis(dA)
    assert N.shape == (6, 4)
    null = np.linalg.svd(T)[2][4:]  # (2, 6): T @ null.T = 0
    np.testing.assert_allclose(np.tensordot(null, dA, axes=1), 0, atol=BMI_GAUGE_ATOL)

    step = bmi_step(A0, dA, trust_radius=1.0, basis=N)
    assert step.effective_parameters == 4
    np.testing.assert_allclose(null @ step.delta, 0, atol=BMI_GAUGE_ATOL)
    assert_step_certificate(A0, dA, step)

    result = iterate(np.zeros(6), *affine(A0, dA), TARGET, 20, basis=N)
    assert result.converged, result.reason
    assert rho(A0 + np.tensordot(result.theta, dA, axes=1)) <= TARGET


def test_mildly_nonlinear_family_converges_on_true_jacobians() -> None:
    A0, dA, _ = planted(6, 4, SEED + 3, scale=1.5)
    B = np.random.default_rng(SEED + 3).standard_normal((6, 6)) * 0.1

    def jacobian(th: np.ndarray) -> np.ndarray:
        return A0 + np.tensordot(th, dA, axes=1) + (th @ th) * B

    def sensitivities(th: np.ndarray) -> np.ndarray:
        return dA + 2 * th[:, None, None] * B

    result = iterate(np.zeros(4), jacobian, sensitivities, TARGET, 30, trust_radius=0.5)
    assert result.converged, result.reason
    assert rho(jacobian(result.theta)) <= TARGET
    # The recorded radii are the true ones, not the linear model's.
    theta = np.zeros(4)
    accepted = [rec for rec in result.history if rec.accepted]
    for rec, step in zip(accepted, result.steps, strict=True):
        theta = theta + step.delta
        assert rec.radius == pytest.approx(rho(jacobian(theta)), rel=1e-12)
    assert any(abs(r.radius - r.predicted_radius) > 1e-6 for r in accepted)


def test_linear_constraint_and_accept_callback() -> None:
    A0, dA, _ = planted(5, 3, SEED + 4, scale=2.0)
    assert rho(A0) > 1
    G = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    h = np.array([0.05, 0.05])
    step = bmi_step(A0, dA, trust_radius=1.0, linear_constraint=(G, h))
    assert np.all(G @ step.delta <= h + BMI_LINEAR_ATOL)

    veto = lambda th, A: (False, "gain measure grew")  # noqa: E731
    result = iterate(np.zeros(3), *affine(A0, dA), TARGET, 10, min_trust_radius=0.2, accept=veto)
    assert not result.converged and "trust radius" in result.reason
    assert result.history and all(
        not r.accepted and r.why == "gain measure grew" for r in result.history
    )
    np.testing.assert_array_equal(result.theta, np.zeros(3))


def test_hull_membership_and_hand_computed_distance() -> None:
    rng = np.random.default_rng(SEED + 5)
    V = [rng.standard_normal((3, 3)) for _ in range(2)]
    distance, weights = hull_distance(0.3 * V[0] + 0.7 * V[1], V)
    assert distance <= BMI_HULL_ATOL
    np.testing.assert_allclose(weights, [0.3, 0.7], atol=BMI_HULL_ATOL)
    # diag(2, -1) vs conv{0, I}: max(|2 - l|, |-1 - l|) is smallest, 1.5, at l = 1/2.
    distance, weights = hull_distance(np.diag([2.0, -1.0]), [np.zeros((2, 2)), np.eye(2)])
    assert distance == pytest.approx(1.5, abs=BMI_HULL_ATOL)
    np.testing.assert_allclose(weights, [0.5, 0.5], atol=BMI_HULL_ATOL)


def test_theorem2_hull_alone_is_not_a_proof() -> None:
    # Two nilpotent (Schur) vertices whose midpoint has rho = 1.
    V = [np.array([[0.0, 2.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]])]
    A = 0.5 * (V[0] + V[1])
    cert = certify(A, V, np.eye(2))
    assert cert.in_hull and rho(A) == pytest.approx(1.0)
    assert not cert.stable and not cert.common_certificate
    assert cert.lyapunov_rate == pytest.approx(lyapunov_rate(A, np.eye(2)))


def test_check_step_refuses_tampered_results() -> None:
    A0, dA, _ = planted(4, 3, SEED + 6, scale=0.5)
    step = bmi_step(A0, dA, trust_radius=1.0)
    args = (A0, dA, step.delta, step.W, step.mode, step.level, step.delta_bound, 1.0)
    margin, cond = check_step(*args)
    assert margin == pytest.approx(step.lmi_margin) and cond == pytest.approx(step.W_condition)

    indefinite = step.W - 2 * np.linalg.eigvalsh(step.W)[-1] * np.eye(4)
    for tampered, what in [
        ((A0, dA, step.delta, indefinite, *args[4:]), "not positive definite"),
        ((*args[:6], 0.5 * step.delta @ step.delta - 1e-3, 1.0), "delta ="),
        ((*args[:5], 1.5 if step.mode == "beta" else 0.999, *args[6:]), "LMI minimum"),
        ((*args[:7], 0.5 * step.delta_norm), "trust radius"),
    ]:
        if what == "LMI minimum" and step.mode == "beta":
            tampered = (*args[:5], 0.5 * step.predicted_radius, *args[6:])
        with pytest.raises(SynthesisError, match=what) as info:
            check_step(*tampered)  # type: ignore[arg-type]
        assert "\n" not in str(info.value)
    # The paper-form LMI used by the check is the one documented.
    assert lmi_matrix(A0, np.eye(4), "beta", 2.0).shape == (8, 8)

    # A solver that reports "optimal" at loose tolerances (1e-1 gaps and feasibility)
    # returns an LMI violated by far more than LMI_CHECK_MARGIN: bmi_step's numpy recheck
    # refuses it, whatever the solver status said.
    loose = {"max_threads": 1, "tol_gap_abs": 0.1, "tol_gap_rel": 0.1, "tol_feas": 0.1}
    for mode in ("beta", "gamma"):
        with pytest.raises(SynthesisError, match="BMI step check: LMI minimum eigenvalue"):
            bmi_step(A0, dA, trust_radius=1.0, mode=mode, solver_options=loose)
    bmi_step(A0, dA, trust_radius=1.0, mode="beta")  # default tolerances pass the recheck


def test_fit_lyapunov_W_bounds_the_rate() -> None:
    A0, _, _ = planted(5, 1, SEED + 7, rho_S=0.5, scale=2.0)
    r = rho(A0)
    W = fit_lyapunov_W(A0, 1.05 * r)
    assert np.linalg.eigvalsh(W)[0] == pytest.approx(1.0)
    assert r <= lyapunov_rate(A0, W) < 1.05 * r
    with pytest.raises(SynthesisError, match="bound"):
        fit_lyapunov_W(A0, r)
