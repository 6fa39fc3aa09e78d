"""BMI synthesis engine on planted problems, checked in numpy independently of the engine.

Planted family: ``A(theta) = A0 + sum theta_k dA_k`` with ``A0 = S - sum Delta*_k dA_k``
and ``S`` Schur, so ``theta = Delta*`` stabilizes ``A0``. Certificates are recomputed
here from the returned ``Delta`` and ``W`` (Cholesky factors, eigenvalues, matrix
powers), not read off the result objects.
"""

from __future__ import annotations

import numpy as np
import pytest

from synth.errors import SynthesisError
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
from synth.synthesis.bmi import (
    CHECK_RTOL,
    RATE_RTOL,
    certified_weight,
    step_problem,
    transient_bound,
)
from synth.synthesis.settings import DEFAULT_SOLVER_OPTIONS, KAPPA
from tests.tolerances import BMI_GAUGE_ATOL, BMI_HULL_ATOL, BMI_LINEAR_ATOL

SEED = 20240611
TARGET = 0.9


def rho(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def rate_of(A: np.ndarray, W: np.ndarray) -> float:
    """||L^-1 A L||_2 for W = L L^T, by numpy's own Cholesky and solve."""
    L = np.linalg.cholesky(W)
    return float(np.linalg.norm(np.linalg.solve(L, A @ L), 2))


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


def assert_step_certificate(A0: np.ndarray, dA: np.ndarray, step, kappa: float = KAPPA) -> None:
    """Recompute the step's certificate in numpy from (Delta, W, rate)."""
    A_bar = A0 + np.tensordot(step.delta, dA, axes=1)
    eig = np.linalg.eigvalsh(step.W)
    assert eig[0] >= 1 - CHECK_RTOL and eig[-1] <= kappa * (1 + CHECK_RTOL)
    # the paper's LMI (42) with c = rate^2: [[W, Abar W], [*, c W]] >= 0
    AW = A_bar @ step.W
    lmi = np.block([[step.W, AW], [AW.T, step.rate**2 * step.W]])
    assert np.linalg.eigvalsh(lmi)[0] >= -CHECK_RTOL * np.linalg.norm(lmi, 2)
    assert rate_of(A_bar, step.W) <= step.rate * (1 + CHECK_RTOL)
    assert step.delta_norm <= step.trust_radius * (1 + BMI_LINEAR_ATOL)
    assert rho(A_bar) == pytest.approx(step.predicted_radius, rel=1e-12)


def test_planted_family_reaches_target_with_monotone_certified_decrease() -> None:
    A0, dA, _ = planted(6, 4, SEED, scale=1.5)
    assert rho(A0) > 1.5  # strongly unstable start

    lines: list[str] = []
    result = iterate(
        np.zeros(4), *affine(A0, dA), TARGET, 30, trust_radius=0.5,
        progress=lambda rec: lines.append(rec.line()),
    )  # fmt: skip
    assert result.converged, result.reason
    A_final = A0 + np.tensordot(result.theta, dA, axes=1)
    assert rho(A_final) <= rate_of(A_final, result.W) <= TARGET
    assert result.rate == pytest.approx(rate_of(A_final, result.W), rel=1e-10)
    assert len(lines) == len(result.history) and all("\n" not in s for s in lines)
    # Every accepted step's certificate, rechecked from its Delta and W, and the certified
    # rate of the TRUE Jacobian decreases at every accepted step.
    theta = np.zeros(4)
    accepted = [rec for rec in result.history if rec.accepted]
    for rec, step in zip(accepted, result.steps, strict=True):
        A_l = A0 + np.tensordot(theta, dA, axes=1)
        assert_step_certificate(A_l, dA, step)
        theta = theta + step.delta
        assert rec.rate == pytest.approx(rate_of(A0 + np.tensordot(theta, dA, axes=1), step.W))
        assert rec.rate < rec.rate_before
    np.testing.assert_allclose(theta, result.theta, rtol=0, atol=1e-14)
    # The transient the certificate claims, against matrix powers computed here.
    bound = np.sqrt(np.linalg.cond(result.W))
    P = np.eye(6)
    for k in range(1, 60):
        P = P @ A_final
        assert np.linalg.norm(P, 2) <= bound * result.rate**k * (1 + 1e-9)
    cert = certify(A_final, result.approximations, result.W)
    assert cert.stable and cert.lyapunov_rate == pytest.approx(result.rate, rel=1e-10)


def test_known_optimum_of_a_shifted_family() -> None:
    # A(theta) = diag(3, 2.6) + theta I: rho is smallest, 0.2, at theta = -2.8, where the
    # matrix is normal and W = I certifies exactly rho.
    A0, dA = np.diag([3.0, 2.6]), np.eye(2)[None]
    result = iterate(np.zeros(1), *affine(A0, dA), 0.0, 40, trust_radius=0.5)
    assert not result.converged
    assert result.theta[0] == pytest.approx(-2.8, abs=0.01)
    assert 0.2 <= result.rate <= 0.2 * (1 + 10 * RATE_RTOL)


def test_kappa_bounds_the_transient_of_a_nilpotent_family() -> None:
    # A(theta) = [[0, 10], [theta, 0]]: theta = 0 is nilpotent (rho 0) but
    # ||A|| = 10. With cond(W) <= kappa the best certified rate at theta = 0 is
    # 10 / sqrt(kappa) (W = diag(kappa, 1)): the cap trades rate for transient.
    A0 = np.array([[0.0, 10.0], [0.0, 0.0]])
    for kappa in (4.0, 100.0):
        W, rate = certified_weight(A0, kappa)
        assert np.linalg.cond(W) <= kappa * (1 + 1e-9)
        assert rate == pytest.approx(10 / np.sqrt(kappa), rel=1e-3)
        assert transient_bound(A0)[0] == pytest.approx(10.0)


def test_transient_bound_against_powers() -> None:
    A, _, _ = planted(5, 1, SEED + 8, rho_S=0.5, scale=1.0)
    A = A / (1.2 * rho(A))
    powers = [np.linalg.norm(np.linalg.matrix_power(A, k), 2) for k in range(1, 300)]
    value, k = transient_bound(A)
    assert value == pytest.approx(max(powers), rel=1e-12) and powers[k - 1] == value
    W, rate = certified_weight(A, 1e4)
    assert rho(A) <= rate < 1
    assert all(p <= np.sqrt(np.linalg.cond(W)) * rate ** (i + 1) * (1 + 1e-9)
               for i, p in enumerate(powers))  # fmt: skip


@pytest.mark.parametrize("m", [0, 2])
def test_step_problems_are_dpp(m: int) -> None:
    sp = step_problem(4, 3, m)
    assert sp.problem.is_dpp()
    assert step_problem(4, 3, m) is sp  # built once, re-solved from parameters


def test_gauge_basis_removes_null_directions() -> None:
    A0, dA4, _ = planted(5, 4, SEED + 2, scale=1.0)
    rng = np.random.default_rng(SEED + 2)
    T = rng.standard_normal((4, 6))  # 6 parameters acting through a rank-4 map
    dA = np.tensordot(T.T, dA4, axes=1)
    N = sensitivity_basis(dA)
    assert N.shape == (6, 4)
    null = np.linalg.svd(T)[2][4:]  # (2, 6): T @ null.T = 0
    np.testing.assert_allclose(np.tensordot(null, dA, axes=1), 0, atol=BMI_GAUGE_ATOL)

    W0, _ = certified_weight(A0)
    step = bmi_step(A0, dA, W0, trust_radius=1.0, basis=N)
    np.testing.assert_allclose(null @ step.delta, 0, atol=BMI_GAUGE_ATOL)
    assert_step_certificate(A0, dA, step)

    result = iterate(np.zeros(6), *affine(A0, dA), TARGET, 30, basis=N)
    assert result.converged, result.reason
    assert rho(A0 + np.tensordot(result.theta, dA, axes=1)) <= TARGET


def test_mildly_nonlinear_family_converges_on_true_jacobians() -> None:
    A0, dA, _ = planted(6, 4, SEED + 3, scale=1.5)
    B = np.random.default_rng(SEED + 3).standard_normal((6, 6)) * 0.1

    def jacobian(th: np.ndarray) -> np.ndarray:
        return A0 + np.tensordot(th, dA, axes=1) + (th @ th) * B

    def sensitivities(th: np.ndarray) -> np.ndarray:
        return dA + 2 * th[:, None, None] * B

    result = iterate(np.zeros(4), jacobian, sensitivities, TARGET, 40, trust_radius=0.5)
    assert result.converged, result.reason
    assert rate_of(jacobian(result.theta), result.W) <= TARGET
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
    W0, _ = certified_weight(A0)
    step = bmi_step(A0, dA, W0, trust_radius=1.0, linear_constraint=(G, h))
    assert np.all(G @ step.delta <= h + BMI_LINEAR_ATOL)
    assert step.rate < step.rate_start

    veto = lambda th, A: (False, "gain measure grew")  # noqa: E731
    result = iterate(np.zeros(3), *affine(A0, dA), TARGET, 10, min_trust_radius=0.2, accept=veto)
    assert not result.converged and "trust radius" in result.reason
    assert result.history and all(
        not r.accepted and r.why == "gain measure grew" for r in result.history
    )
    np.testing.assert_array_equal(result.theta, np.zeros(3))


def test_no_certified_decrease_stops_in_one_line() -> None:
    A0 = np.diag([2.0, 0.5, -0.3])
    result = iterate(np.zeros(4), lambda th: A0, lambda th: np.zeros((4, 3, 3)), TARGET, 5)
    assert not result.converged and "certifies a lower rate" in result.reason
    assert "\n" not in result.reason and len(result.history) == 1


def test_check_step_refuses_tampered_results() -> None:
    A0, dA, _ = planted(4, 3, SEED + 6, scale=0.5)
    W0, _ = certified_weight(A0)
    step = bmi_step(A0, dA, W0, trust_radius=1.0)
    args = (A0, dA, step.delta, step.W, step.rate, KAPPA, 1.0)
    cond, margin = check_step(*args)
    assert cond == pytest.approx(step.W_condition) and margin == pytest.approx(step.lmi_margin)

    for tampered, what in [
        ((A0, dA, step.delta, 0.5 * step.W, *args[4:]), "eigenvalues of W"),
        ((*args[:4], 0.9 * step.rate, *args[5:]), "exceeds the rate"),
        ((*args[:5], 0.5 * np.linalg.cond(step.W), 1.0), "eigenvalues of W"),
        ((*args[:6], 0.5 * step.delta_norm), "trust radius"),
    ]:
        with pytest.raises(SynthesisError, match=what) as info:
            check_step(*tampered)  # type: ignore[arg-type]
        assert "\n" not in str(info.value)

    # A solver that reports "optimal" at loose tolerances returns points the numpy recheck
    # refuses; the step counts them as infeasible, so whatever it returns is certified.
    loose = {"max_threads": 1, "tol_gap_abs": 0.1, "tol_gap_rel": 0.1, "tol_feas": 0.1}
    loose_step = bmi_step(A0, dA, W0, trust_radius=1.0, solver_options=loose)
    assert_step_certificate(A0, dA, loose_step)


def test_default_step_solves_with_the_default_solver_options(monkeypatch) -> None:
    """Without ``solver_options`` every SDP gets exactly ``DEFAULT_SOLVER_OPTIONS``.

    Also after a solve with other options on the same cached problem: a warm-started
    Clarabel keeps the settings its caller does not name.
    """
    import cvxpy as cp

    A0, dA, _ = planted(3, 2, SEED + 9, scale=0.5)
    W0, _ = certified_weight(A0)
    loose = {"max_threads": 1, "tol_gap_abs": 0.1, "tol_gap_rel": 0.1, "tol_feas": 0.1}
    bmi_step(A0, dA, W0, trust_radius=1.0, solver_options=loose)
    seen: list[dict] = []
    solve = cp.Problem.solve

    def spy(problem: cp.Problem, *args: object, **kwargs: object) -> object:
        seen.append({k: v for k, v in kwargs.items() if k not in ("solver", "warm_start")})
        return solve(problem, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", spy)
    step = bmi_step(A0, dA, W0, trust_radius=1.0)
    assert step.solves == len(seen) > 0
    assert all(options == dict(DEFAULT_SOLVER_OPTIONS) for options in seen), seen
    explicit = bmi_step(A0, dA, W0, trust_radius=1.0, solver_options=DEFAULT_SOLVER_OPTIONS)
    np.testing.assert_array_equal(explicit.delta, step.delta)
    np.testing.assert_array_equal(explicit.W, step.W)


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


def test_fit_lyapunov_W_bounds_the_rate() -> None:
    A0, _, _ = planted(5, 1, SEED + 7, rho_S=0.5, scale=2.0)
    r = rho(A0)
    W = fit_lyapunov_W(A0, 1.05 * r)
    assert np.linalg.eigvalsh(W)[0] == pytest.approx(1.0)
    assert r <= lyapunov_rate(A0, W) < 1.05 * r
    with pytest.raises(SynthesisError, match="bound"):
        fit_lyapunov_W(A0, r)


def test_radius_gradient_matches_central_differences() -> None:
    from synth.synthesis.nonsmooth import radius_gradient

    A0, dA, _ = planted(6, 3, SEED + 9, scale=1.0)
    rho0, grad = radius_gradient(A0, dA)
    assert rho0 == pytest.approx(rho(A0), rel=1e-12)
    h = 1e-6
    for k in range(3):
        fd = (rho(A0 + h * dA[k]) - rho(A0 - h * dA[k])) / (2 * h)
        assert grad[k] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_bfgs_reaches_a_nonsmooth_minimum() -> None:
    """rho = max(|1 + a + b|, |2 + a - b|): a kink at its minimum 0, (a, b) = (-1.5, 0.5)."""
    from synth.synthesis.nonsmooth import bfgs_minimize, radius_gradient

    dA = np.array([np.diag([1.0, 1.0]), np.diag([1.0, -1.0])])
    A0 = np.diag([1.0, 2.0])
    result = bfgs_minimize(
        lambda th: radius_gradient(A0 + np.tensordot(th, dA, axes=1), dA),
        np.zeros(2), max_evaluations=400,
    )  # fmt: skip
    assert result.value < 1e-4, result.reason
    np.testing.assert_allclose(result.x, [-1.5, 0.5], atol=1e-3)
    assert result.value == pytest.approx(rho(A0 + np.tensordot(result.x, dA, axes=1)))
    assert all(b <= a for a, b in zip(result.history, result.history[1:], strict=False))


def direct_transient(A: np.ndarray, powers: int = 400) -> float:
    """``max_{1 <= k <= powers} ||A^k||_2`` by plain matrix powers."""
    P, best = np.eye(A.shape[0]), 0.0
    for _ in range(powers):
        P = P @ A
        best = max(best, float(np.linalg.norm(P, 2)))
    return best


def test_transient_gradient_matches_central_differences() -> None:
    from synth.synthesis.nonsmooth import transient_gradient

    # non-normal and stable: the largest power norm is at k > 1, so the sum over j counts
    rng = np.random.default_rng(SEED + 11)
    A0 = np.diag([0.9, 0.85, 0.5, -0.3]) + np.triu(rng.normal(size=(4, 4)), 1) * 3.0
    dA = rng.normal(size=(3, 4, 4))
    T0, grad = transient_gradient(A0, dA)
    assert T0 == pytest.approx(direct_transient(A0), rel=1e-12)
    assert T0 > float(np.linalg.norm(A0, 2)) * 1.1  # the maximum is not at k = 1
    h = 1e-6
    for k in range(3):
        fd = (direct_transient(A0 + h * dA[k]) - direct_transient(A0 - h * dA[k])) / (2 * h)
        assert grad[k] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_bounded_bfgs_meets_the_transient_cap_at_the_least_rho() -> None:
    """``A = [[l, b], [0, l]]``, ``l = 0.9 - t``, ``b = 1 + 20 t``: rho falls with ``t`` while
    the transient grows, so the least rho with ``T <= cap`` is at the root of ``T = cap``
    (bisection on direct matrix powers here)."""
    from synth.synthesis.nonsmooth import bfgs_minimize, bounded_radius_gradient

    def A_of(t: float) -> np.ndarray:
        return np.array([[0.9 - t, 1.0 + 20.0 * t], [0.0, 0.9 - t]])

    dA = np.array([[[-1.0, 20.0], [0.0, -1.0]]])
    cap = 12.0
    lo, hi = 0.0, 0.8  # T(lo) < cap < T(hi)
    assert direct_transient(A_of(lo)) < cap < direct_transient(A_of(hi))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if direct_transient(A_of(mid)) < cap else (lo, mid)
    result = bfgs_minimize(
        lambda th: bounded_radius_gradient(A_of(float(th[0])), dA, cap),
        np.zeros(1), max_evaluations=300,
    )  # fmt: skip
    t = float(result.x[0])
    assert direct_transient(A_of(t)) <= cap * (1 + 1e-4)
    assert rho(A_of(t)) == pytest.approx(0.9 - lo, abs=1e-4), result.reason
    with pytest.raises(SynthesisError, match="cap"):
        bounded_radius_gradient(A_of(0.0), dA, 0.0)


def test_bounded_minimize_raises_the_penalty_until_the_cap_holds() -> None:
    """Planted: ``rho = (x - 2)^2 + 0.1``, ``T = cap e^(x - 1)``, so the cap binds at
    ``x* = 1`` with multiplier ``-rho'(1) = 2``. Weight 1 is below it (its minimum,
    ``x = 1.5``, breaks the cap); weight 10 is above it (minimum at ``x*``)."""
    from synth.synthesis.nonsmooth import (
        TRANSIENT_CAP_RTOL,
        TRANSIENT_PENALTY_GROWTH,
        TRANSIENT_PENALTY_WEIGHT,
        bfgs_minimize,
        bounded_minimize,
    )

    cap = 30.0

    def objective(weight: float):
        def f(x: np.ndarray) -> tuple[float, np.ndarray]:
            t = float(x[0])
            value, slope = (t - 2.0) ** 2 + 0.1, 2.0 * (t - 2.0)
            if t > 1.0:  # w log(T / cap) = w (t - 1)
                value, slope = value + weight * (t - 1.0), slope + weight
            return value, np.array([slope])

        return f

    def transient(x: np.ndarray) -> float:
        return cap * float(np.exp(x[0] - 1.0))

    alone = bfgs_minimize(objective(TRANSIENT_PENALTY_WEIGHT), np.zeros(1), max_evaluations=200)
    assert float(alone.x[0]) == pytest.approx(1.5, abs=1e-6)  # the cap broken by e^0.5
    result, weights = bounded_minimize(objective, transient, cap, np.zeros(1), max_evaluations=400)
    assert weights == [
        TRANSIENT_PENALTY_WEIGHT,
        TRANSIENT_PENALTY_WEIGHT * TRANSIENT_PENALTY_GROWTH,
    ]
    assert transient(result.x) <= cap * (1 + TRANSIENT_CAP_RTOL)
    assert float(result.x[0]) == pytest.approx(1.0, abs=1e-6), result.reason
    assert result.evaluations <= 400 and len(result.history) == result.iterations + 2


def test_extrapolated_steps_decrease_the_certified_rate_in_fewer_iterations() -> None:
    # A far-off planted start with a small trust radius: the plain trust region needs
    # many steps; extrapolating accepted steps along Delta reaches the target sooner,
    # every scaled point certified by its own weight, rechecked here.
    A0, dA, _ = planted(6, 4, SEED + 5, scale=3.0)
    G, h = np.array([[0.0, 0.0, 0.0, 1.0]]), np.array([1.0])  # theta_3 <= 1 caps the scale
    runs = {
        s: iterate(np.zeros(4), *affine(A0, dA), TARGET, 40, trust_radius=0.05,
                   max_step_scale=s, linear_constraint=lambda th: (G, h - G @ th))
        for s in (1.0, 64.0)
    }  # fmt: skip
    plain, scaled = runs[1.0], runs[64.0]
    assert plain.converged and scaled.converged, (plain.reason, scaled.reason)
    assert len(scaled.history) < len(plain.history)
    assert any(rec.step_scale > 1 for rec in scaled.history)
    theta, rate = np.zeros(4), np.inf
    accepted = [rec for rec in scaled.history if rec.accepted]
    for rec, step, W in zip(accepted, scaled.steps, scaled.weights, strict=True):
        assert np.all(G @ (rec.step_scale * step.delta) <= h - G @ theta + BMI_LINEAR_ATOL)
        theta = theta + rec.step_scale * step.delta
        A_l = A0 + np.tensordot(theta, dA, axes=1)
        assert rec.rate == pytest.approx(rate_of(A_l, W), rel=1e-10)
        assert np.linalg.cond(W) <= KAPPA * (1 + CHECK_RTOL)
        assert rec.rate < min(rate, rec.rate_before)
        rate = rec.rate
    np.testing.assert_allclose(theta, scaled.theta, rtol=0, atol=1e-12)
    A_final = A0 + np.tensordot(scaled.theta, dA, axes=1)
    assert rho(A_final) <= rate_of(A_final, scaled.W) <= TARGET


def test_reduced_bmi_stabilizes_a_planted_family_modulo_yaw() -> None:
    """Remark 9 on a planted family: every A(theta)'s yaw column is e_yaw (Prop. 1.1, the
    parameters cannot move it), so rho(A) >= 1 for every theta and the BMI on the whole
    matrix cannot reach the target; on A without its yaw row and column it does. The
    whole matrix's spectrum is then the reduced one plus the yaw's 1 (recomputed here),
    and the reduced certificate is rechecked from its W."""
    n, p, yaw = 6, 4, 2
    A0r, dAr, _ = planted(n - 1, p, SEED + 11, scale=1.5)
    rng = np.random.default_rng(SEED + 12)

    def embed(Ar: np.ndarray, row: np.ndarray) -> np.ndarray:
        """A with A[yaw] = row (the yaw's coupling), column yaw = e_yaw, rest Ar."""
        A = np.zeros((n, n))
        keep = [i for i in range(n) if i != yaw]
        A[np.ix_(keep, keep)] = Ar
        A[yaw, keep] = row
        A[yaw, yaw] = 1.0
        return A

    A0 = embed(A0r, rng.standard_normal(n - 1))
    dA = np.array([embed(d, rng.standard_normal(n - 1)) for d in dAr])
    dA[:, yaw, yaw] = 0.0  # the yaw column does not depend on the parameters
    full = iterate(np.zeros(p), *affine(A0, dA), TARGET, 10, trust_radius=0.5)
    assert not full.converged
    assert rho(A0 + np.tensordot(full.theta, dA, axes=1)) >= 1.0 - 1e-12

    def reduced(th: np.ndarray) -> np.ndarray:
        return np.delete(np.delete(A0 + np.tensordot(th, dA, axes=1), yaw, 0), yaw, 1)

    sens = np.delete(np.delete(dA, yaw, 1), yaw, 2)
    result = iterate(np.zeros(p), reduced, lambda th: sens, TARGET, 30, trust_radius=0.5)
    assert result.converged, result.reason
    A_final = A0 + np.tensordot(result.theta, dA, axes=1)
    Ar = reduced(result.theta)
    np.testing.assert_allclose(A_final[:, yaw], np.eye(n)[:, yaw], rtol=0, atol=0)
    spectrum = np.sort_complex(np.linalg.eigvals(A_final))
    expected = np.sort_complex(np.append(np.linalg.eigvals(Ar), 1.0))
    np.testing.assert_allclose(spectrum, expected, rtol=0, atol=BMI_LINEAR_ATOL)
    assert rho(Ar) <= rate_of(Ar, result.W) <= TARGET
