"""The trace-certified rate (synth.synthesis.trace), checked in numpy independently.

Each claim is recomputed here: the Stein residual and the trace of W, the Lyapunov
inequality through numpy's Cholesky, the transient bound against matrix powers, the
gradient against central differences, and BFGS on a planted family.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from synth.errors import SynthesisError
from synth.synthesis.nonsmooth import bfgs_minimize
from synth.synthesis.trace import trace_rate, trace_weight
from tests.test_bmi import planted, rate_of, rho

SEED = 20261218
#: The root tr W = kappa is solved to 1e-12 in gamma; W then has tr W = kappa to a few
#: Stein-solve round-offs (cond ~ kappa), 1e-9 relative.
TRACE_RTOL = 1e-9
#: Central differences of gamma_kappa at h = 1e-6: truncation ~ h^2 |gamma'''| ~ 1e-12,
#: round-off ~ 1e-12 * gamma / h ~ 1e-6 of the derivative; 1e-5 relative.
GRADIENT_RTOL = 1e-5


@pytest.mark.parametrize("n", [1, 3, 8, 16])
def test_rate_certifies_the_trace_and_the_transient(n: int) -> None:
    rng = np.random.default_rng(SEED + n)
    A = rng.standard_normal((n, n))
    A *= 0.9 / rho(A)
    kappa = 10.0 * n * n
    result = trace_rate(A, kappa)
    W = result.W
    # W is the Stein solution at gamma with tr W = kappa and W >= I
    Ag = A / result.rate
    assert np.abs(Ag @ W @ Ag.T - W + np.eye(n)).max() <= TRACE_RTOL * kappa
    assert np.trace(W) == pytest.approx(kappa, rel=TRACE_RTOL)
    assert np.linalg.eigvalsh(W)[0] >= 1.0 - TRACE_RTOL
    # it certifies the rate (A W A^T <= gamma^2 W) above rho(A)
    assert rho(A) < result.rate
    assert rate_of(A, W) <= result.rate * (1 + TRACE_RTOL)
    # and ||A^k|| <= sqrt(kappa) gamma^k for every power, computed directly
    power = np.eye(n)
    for k in range(1, 400):
        power = power @ A
        assert np.linalg.norm(power, 2) <= math.sqrt(kappa) * result.rate**k * (1 + 1e-9)


def test_rate_of_a_nilpotent_matrix_by_hand() -> None:
    # W = I + (A/g)(A/g)^T = diag(1 + 1/g^2, 1): tr W = 2 + 1/g^2 = kappa
    result = trace_rate(np.array([[0.0, 1.0], [0.0, 0.0]]), 10.0)
    assert result.rate == pytest.approx(1.0 / math.sqrt(8.0), rel=1e-12)
    np.testing.assert_allclose(result.W, np.diag([9.0, 1.0]), rtol=1e-10)


def test_rate_falls_towards_rho_as_kappa_grows() -> None:
    A, _, _ = planted(6, 1, SEED, rho_S=0.7, scale=0.0)
    rates = [trace_rate(A, kappa).rate for kappa in (50.0, 1e3, 1e5, 1e8)]
    assert all(b < a for a, b in zip(rates, rates[1:], strict=False))
    assert rho(A) < rates[-1] < rho(A) * (1 + 1e-2)


def test_gradient_matches_central_differences() -> None:
    A0, dA, _ = planted(7, 4, SEED + 1, rho_S=0.8, scale=0.3)
    kappa = 500.0
    result = trace_rate(A0, kappa, dA)
    h = 1e-6
    for k in range(4):
        fd = (trace_rate(A0 + h * dA[k], kappa).rate - trace_rate(A0 - h * dA[k], kappa).rate) / (
            2 * h
        )
        assert result.gradient[k] == pytest.approx(fd, rel=GRADIENT_RTOL, abs=1e-9)


def test_bfgs_on_the_rate_stabilizes_a_planted_family_with_its_bound() -> None:
    # A0 + sum theta_k dA_k = S (rho 0.5) at theta = Delta*; the start is unstable
    A0, dA, d_star = planted(6, 3, SEED + 2, rho_S=0.5, scale=1.0)
    assert rho(A0) > 1.0
    kappa = 400.0

    def f(theta: np.ndarray) -> tuple[float, np.ndarray]:
        A = A0 + np.tensordot(theta, dA, axes=1)
        result = trace_rate(A, kappa, dA)
        return result.rate, result.gradient

    found = bfgs_minimize(f, np.zeros(3), max_evaluations=300)
    A = A0 + np.tensordot(found.x, dA, axes=1)
    # no worse than the planted point, stable, and its transient within sqrt(kappa)
    assert found.value <= trace_rate(A0 + np.tensordot(d_star, dA, axes=1), kappa).rate + 1e-6
    assert rho(A) < found.value < 1.0
    assert all(b <= a for a, b in zip(found.history, found.history[1:], strict=False))
    power, worst = np.eye(6), 0.0
    for _ in range(200):
        power = power @ A
        worst = max(worst, float(np.linalg.norm(power, 2)))
    assert worst <= math.sqrt(kappa)


def test_bad_arguments_name_the_problem() -> None:
    A = np.diag([0.5, 0.2])
    with pytest.raises(SynthesisError, match="kappa 2 must exceed the dimension 2"):
        trace_rate(A, 2.0)
    with pytest.raises(SynthesisError, match="gamma 0.4 <= rho"):
        trace_weight(A, 0.4)
    zero = trace_rate(np.zeros((3, 3)), 10.0, np.ones((2, 3, 3)))
    assert zero.rate == 0.0 and zero.gradient.shape == (2,)
