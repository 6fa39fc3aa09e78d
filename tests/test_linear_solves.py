"""The SX mass-matrix solve (unpivoted LDLᵀ) against numpy's LU on SPD matrices."""

from __future__ import annotations

import casadi as ca
import numpy as np

from synth.control.linear_solves import ldl_solve

#: Relative residual-free error of a backward-stable solve: ~cond(A) eps; the matrices
#: below have cond <= 1e4, so 1e-11 of the solution's size leaves a 20x margin.
SOLVE_RTOL = 1e-11


def _ldl(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    n, k = B.shape
    a, b = ca.SX.sym("A", n, n), ca.SX.sym("B", n, k)
    return np.asarray(ca.Function("ldl", [a, b], [ldl_solve(a, b)])(A, B))


def test_ldl_solve_matches_numpy_on_random_spd_matrices() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 2, 6, 9, 12):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        A = Q @ np.diag(np.logspace(0, 4, n)) @ Q.T  # cond 1e4
        B = rng.standard_normal((n, 3))
        X = _ldl(A, B)
        assert np.max(np.abs(X - np.linalg.solve(A, B))) <= SOLVE_RTOL * np.max(np.abs(X))


def test_ldl_solve_of_the_mass_matrix_with_the_actuation_columns() -> None:
    """biped3d's M(q) at seeded states, right-hand sides (B, h) as the closed loop's."""
    from generated.biped3d import model

    rng = np.random.default_rng(1)
    for _ in range(5):
        q, dq = rng.uniform(-0.6, 0.6, model.n_q), rng.uniform(-1.0, 1.0, model.n_q)
        M = model.M("R", q)
        rhs = np.column_stack([model.B, model.h("R", q, dq)])
        X = _ldl(M, rhs)
        reference = np.linalg.solve(M, rhs)
        assert np.max(np.abs(X - reference)) <= SOLVE_RTOL * np.max(np.abs(reference))
