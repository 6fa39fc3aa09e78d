"""Linear solves inside the closed-loop expressions: the mass matrix by LDLᵀ, the rest by QR.

The closed loops solve with the pinned mass matrix M(q) (symmetric positive definite)
and with the decoupling matrix (square, not symmetric). On MX graphs (the compiled
functions the scipy route and the analysis call) both are CasADi's run-time QR. On SX
graphs (the compiled stepper's field, generated as straight-line C) CasADi's symbolic
``solve`` expands a QR factorization; for M an unpivoted LDLᵀ is backward stable and
about a third of the instructions (9 × 9 with 7 right-hand sides on biped3d: 2,521 → 1,159;
one right-hand side: 1,836 → 601), so :func:`mass_solve` uses it there. The two routes
then solve M by different factorizations and agree to round-off (tests/test_stepper.py).
"""

from __future__ import annotations

from typing import Any

import casadi as ca

__all__ = ["ldl_solve", "mass_solve", "general_solve"]


def ldl_solve(A: ca.SX, B: ca.SX) -> ca.SX:
    """``X = A⁻¹ B`` for a symmetric positive definite SX ``A`` ``(n, n)``, ``B`` ``(n, k)``.

    Unpivoted LDLᵀ read from A's lower triangle (no square roots; one division per
    pivot), then a forward, a diagonal and a backward substitution per column of B.
    Structural zeros of B (unit columns such as the actuation matrix) cost nothing:
    SX folds the products with them.
    """
    n = A.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    pivot: list[Any] = [None] * n
    inverse_pivot: list[Any] = [None] * n
    for j in range(n):
        scaled = [L[j][k] * pivot[k] for k in range(j)]  # row j of L D
        pivot[j] = A[j, j] - _dot(L[j][:j], scaled)
        inverse_pivot[j] = 1 / pivot[j]
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - _dot(L[i][:j], scaled)) * inverse_pivot[j]
    columns = []
    for c in range(B.shape[1]):
        y: list[Any] = []
        for i in range(n):
            y.append(B[i, c] - _dot(L[i][:i], y))
        w = [y[i] * inverse_pivot[i] for i in range(n)]
        x: list[Any] = [None] * n
        for i in reversed(range(n)):
            x[i] = w[i] - _dot([L[k][i] for k in range(i + 1, n)], x[i + 1 :])
        columns.append(ca.vertcat(*x))
    return ca.horzcat(*columns)


def _dot(a: list[Any], b: list[Any]) -> Any:
    total: Any = ca.SX(0)
    for u, v in zip(a, b, strict=True):
        total = total + u * v
    return total


def mass_solve(M: Any, B: Any, symbolic: bool) -> Any:
    """``M⁻¹ B`` for the mass matrix: LDLᵀ on SX (``symbolic``), run-time QR on MX."""
    return ldl_solve(M, B) if symbolic else ca.solve(M, B, "qr")


def general_solve(A: Any, b: Any, symbolic: bool) -> Any:
    """``A⁻¹ b`` for a square matrix: CasADi's symbolic solve on SX, run-time QR on MX."""
    return ca.solve(A, b) if symbolic else ca.solve(A, b, "qr")
