"""Gauss-Legendre collocation of linear time-varying systems (synth.analysis.collocation).

Against independent computations on a seeded 5 x 5 system ``J(t) = A0 + sin(3 t) A1 - 5 I``:
DOP853 at 1e-13 for ``Phi(T)``, central differences for the exact discrete derivative,
the full block system for the coupling block, and the order-6 error decay.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from synth.analysis import collocation

N_STATE = 5
T_END = 1.3
#: DOP853 reference tolerance (rtol = atol).
REFERENCE_TOL = 1e-13
#: 64 equal steps of the order-6 method: measured error 6e-11 relative.
PHI_RTOL = 1e-9
#: Each halving of the step must shrink the error at least this much (2^6 = 64 ideal;
#: measured 80, 69, 65 from 8 to 64 steps).
MIN_HALVING_RATIO = 40.0
#: The discrete derivative vs central differences of Phi(T) (step 1e-6): the
#: differencing error, ~1e-9 measured.
DERIVATIVE_RTOL = 1e-7


def _system(seed: int = 0) -> tuple:
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(N_STATE, N_STATE))
    A1 = 2.0 * rng.normal(size=(N_STATE, N_STATE))

    def J(t: float) -> np.ndarray:
        return A0 + np.sin(3.0 * t) * A1 - 5.0 * np.eye(N_STATE)

    return J, rng


def _tabulate(J, edges: np.ndarray) -> np.ndarray:
    return np.array([[J(t) for t in row] for row in collocation.stage_times(edges)])


def _reference(J) -> np.ndarray:
    sol = solve_ivp(
        lambda t, y: (J(t) @ y.reshape(N_STATE, N_STATE)).ravel(),
        (0.0, T_END),
        np.eye(N_STATE).ravel(),
        method="DOP853",
        rtol=REFERENCE_TOL,
        atol=REFERENCE_TOL,
    )
    return sol.y[:, -1].reshape(N_STATE, N_STATE)


def test_order_six_convergence() -> None:
    J, _ = _system()
    ref = _reference(J)
    errors = []
    for steps in (8, 16, 32, 64):
        edges = np.linspace(0.0, T_END, steps + 1)
        Phi, _ = collocation.transition(collocation.propagators(_tabulate(J, edges), edges).R)
        errors.append(np.max(np.abs(Phi - ref)) / np.max(np.abs(ref)))
    assert errors[-1] <= PHI_RTOL
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios >= MIN_HALVING_RATIO)


#: Richardson's estimate of the order-6 scheme overestimates the true error of smooth
#: problems by a bounded factor (measured 1.1 here); 2 leaves room, as for the pair sums.
RICHARDSON_FACTOR = 2.0


def test_richardson_estimate_tracks_the_error() -> None:
    """The pair estimates sum to the true error within a factor of 2 on graded steps."""
    J, _ = _system()
    ref = _reference(J)
    edges = collocation.graded_edges(T_END, 32, rate=3.0, ratio=4.0)
    fine = collocation.propagators(_tabulate(J, edges), edges).R
    coarse = collocation.propagators(_tabulate(J, edges[::2]), edges[::2]).R
    Phi, _ = collocation.transition(fine)
    true = np.max(np.abs(Phi - ref)) / np.max(np.abs(Phi))
    estimate = float(np.sum(collocation.pair_errors(fine, coarse)))
    assert 0.5 * true <= estimate <= 2.0 * true
    # the whole-product Richardson estimate is an upper bound of the same order: it
    # carries the coarse error (2^6 = 64 times the fine one) divided by 2^6 - 1
    richardson = collocation.richardson_error(Phi, collocation.transition(coarse)[0])
    assert true <= richardson <= RICHARDSON_FACTOR * true


def test_graded_edges_nest_and_refine() -> None:
    edges = collocation.graded_edges(0.55, 16, rate=42.0, ratio=30.0)
    assert edges[0] == 0.0 and edges[-1] == 0.55
    steps = np.diff(edges)
    assert np.all(steps > 0)
    assert steps[-1] / steps[0] == pytest.approx(30.0, rel=0.15)
    errors = np.zeros(8)
    errors[3] = 1.0
    refined = collocation.refine_pairs(edges, errors, tol=0.5)
    assert refined.size == edges.size + 2  # one pair split into two
    assert set(edges).issubset(set(refined))


def test_exact_discrete_derivative() -> None:
    J, rng = _system(1)
    edges = np.linspace(0.0, T_END, 17)
    Jt = _tabulate(J, edges)
    dJ = rng.normal(size=Jt.shape)
    prop = collocation.propagators(Jt, edges)
    _, prefix = collocation.transition(prop.R)
    suffix = collocation.suffix_products(prop.R)
    Lam = prop.adjoint_weights(Jt)
    analytic = np.einsum("kab,kibc,kicd,kide,kef->af", suffix, Lam, dJ, prop.Z, prefix)

    def phi(table: np.ndarray) -> np.ndarray:
        return collocation.transition(collocation.propagators(table, edges).R)[0]

    step = 1e-6
    fd = (phi(Jt + step * dJ) - phi(Jt - step * dJ)) / (2 * step)
    assert np.max(np.abs(fd - analytic)) <= DERIVATIVE_RTOL * np.max(np.abs(analytic))


def test_coupling_block_equals_the_full_system() -> None:
    J, rng = _system(2)
    edges = np.linspace(0.0, T_END, 17)
    J11 = _tabulate(J, edges)
    J22 = 0.5 * J11 + 0.1 * rng.normal(size=J11.shape)
    J12 = rng.normal(size=J11.shape)
    p11, p22 = collocation.propagators(J11, edges), collocation.propagators(J22, edges)
    R12 = collocation.coupling_propagators(p11, J11, J12, p22.Z)
    n = N_STATE
    full = np.zeros((16, 3, 2 * n, 2 * n))
    full[..., :n, :n], full[..., :n, n:], full[..., n:, n:] = J11, J12, J22
    R = collocation.propagators(full, edges).R
    assert np.max(np.abs(R[:, :n, n:] - R12)) <= 1e-13 * np.max(np.abs(R12))
    assert np.max(np.abs(R[:, :n, :n] - p11.R)) <= 1e-13
    assert np.max(np.abs(R[:, n:, :n])) == 0.0


#: Two solutions of the same stage equations (or two associations of one product) on
#: this O(1) system: round-off, measured ~1e-15 relative.
SAME_SCHEME_RTOL = 1e-12


def test_second_order_stage_solve_equals_the_full_one() -> None:
    """``[J_qq, I]`` rows: the reduced stage solve gives the full solve's Z, R and Lam."""
    rng = np.random.default_rng(3)
    p, steps = 4, 24
    J = 3.0 * rng.normal(size=(steps, collocation.GAUSS_STAGES, 2 * p, 2 * p))
    J[..., :p, p:] = np.eye(p)
    edges = collocation.graded_edges(T_END, steps, rate=3.0, ratio=4.0)
    assert collocation.second_order(J, p) and not collocation.second_order(J + 1e-3, p)
    full, reduced = (
        collocation.propagators(J, edges),
        collocation.second_order_propagators(J, edges, p),
    )
    np.testing.assert_allclose(reduced.Z, full.Z, rtol=0, atol=SAME_SCHEME_RTOL)
    np.testing.assert_allclose(reduced.R, full.R, rtol=0, atol=SAME_SCHEME_RTOL)
    with pytest.raises(ValueError, match="not of second-order form"):
        collocation.second_order_propagators(J + 1e-3, edges, p)
    # the adjoint weights of the exact derivative, from the same reduced matrix
    Lam = full.adjoint_weights(J)
    scale = np.max(np.abs(Lam))
    for prop in (reduced, full):  # kept M, and M rebuilt (no reduced_matrix)
        np.testing.assert_allclose(
            collocation.second_order_adjoint_weights(prop, J, p) / scale,
            Lam / scale,
            rtol=0,
            atol=SAME_SCHEME_RTOL,
        )
    with pytest.raises(ValueError, match="not of second-order form"):
        collocation.second_order_adjoint_weights(reduced, J + 1e-3, p)


@pytest.mark.parametrize("steps", [1, 2, 7, 16])
def test_pairwise_products_equal_the_sequential_one(steps: int) -> None:
    rng = np.random.default_rng(steps)
    R = np.eye(5) + 0.3 * rng.normal(size=(steps, 5, 5))
    Phi, _ = collocation.transition(R)
    np.testing.assert_allclose(collocation.product(R), Phi, rtol=0, atol=SAME_SCHEME_RTOL)
    R12 = rng.normal(size=(steps, 5, 3))
    R22 = np.eye(3) + 0.3 * rng.normal(size=(steps, 3, 3))
    full = np.zeros((steps, 8, 8))
    full[:, :5, :5], full[:, :5, 5:], full[:, 5:, 5:] = R, R12, R22
    Phi_a, _ = collocation.transition(full)
    np.testing.assert_allclose(
        collocation.block_triangular_product(R, R12, R22), Phi_a, rtol=0, atol=SAME_SCHEME_RTOL
    )
