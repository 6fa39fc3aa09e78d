r"""Structure checks of Theorem 1 and Proposition 1 that users can run on any A.

Theorem 1: the augmented Jacobian is block upper triangular, ``A = [[A11(xi), A12],
[0, A22(eta)]]``, so ``eig(A) = eig(A11) u eig(A22)``, ``A11`` does not depend on the
observer and ``A22`` not on the controller. Proposition 1: with measurements that do not
depend on the yaw ``q[yaw]`` (and a model whose dynamics and impact map do not either),
the yaw column of ``A22`` is the unit vector ``e_yaw``; with a yaw-independent feedback
``Gamma`` the same holds for ``A11`` (one eigenvalue 1: stability modulo yaw).

Every check returns a number (relative to the size of the matrices involved) rather than
a verdict, so callers choose their tolerance. ``compute`` arguments are any callable
``(xi, L) -> A`` ``(2 n_x, 2 n_x)`` in ``(x, e)`` coordinates: the collocation route
(:meth:`synth.analysis.linearization.OrbitLinearization.augmented_jacobian`) or the CVODES one
(:func:`synth.analysis.reference.output_feedback_jacobian`), which integrates the 2 n_x-dimensional
augmented system as a whole and so tests the structure rather than assuming it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from synth.control.observer import ObserverGains

if TYPE_CHECKING:
    from synth.analysis.linearization import OrbitLinearization

__all__ = [
    "lower_left_block",
    "eigenvalue_union_error",
    "spectrum_distance",
    "block_independence",
    "yaw_column_error",
    "yaw_dependence",
    "BlockIndependence",
]

Array = np.ndarray


def _scale(*arrays: Array) -> float:
    return max(float(np.max(np.abs(a))) for a in arrays) or 1.0


def lower_left_block(A: Array, n_x: int) -> float:
    """``max |A[n_x:, :n_x]| / max |A|``: zero for Theorem 1's triangular structure."""
    return float(np.max(np.abs(A[n_x:, :n_x]))) / _scale(A)


def spectrum_distance(a: Array, b: Array) -> float:
    """Largest distance from an eigenvalue in ``a`` to the nearest in ``b``, both ways."""
    return max(
        max(float(np.min(np.abs(b - x))) for x in a),
        max(float(np.min(np.abs(a - x))) for x in b),
    )


def eigenvalue_union_error(A: Array, A11: Array, A22: Array) -> float:
    """Distance between ``eig(A)`` and ``eig(A11) u eig(A22)``.

    The multisets are matched greedily, largest first; relative to the spectral radius
    (at least 1).
    """
    lam = np.linalg.eigvals(A)
    both = list(np.concatenate([np.linalg.eigvals(A11), np.linalg.eigvals(A22)]))
    if lam.size != len(both):
        raise ValueError(f"A has {lam.size} eigenvalues, the blocks {len(both)}")
    worst = 0.0
    for value in lam[np.argsort(-np.abs(lam))]:
        k = int(np.argmin([abs(value - b) for b in both]))
        worst = max(worst, abs(value - both.pop(k)))
    return worst / max(1.0, float(np.max(np.abs(lam))))


@dataclass(frozen=True)
class BlockIndependence:
    """How much each diagonal block moves when the other loop's parameters change.

    Attributes:
        A11_vs_eta: ``max |A11(xi, L') - A11(xi, L)| / max |A11|`` (should be 0).
        A22_vs_xi: ``max |A22(xi', L) - A22(xi, L)| / max |A22|`` (should be 0).
        A11_vs_xi: The same for A11 under the xi change (nonzero: the change is real).
        A22_vs_eta: The same for A22 under the L change (nonzero).
    """

    A11_vs_eta: float
    A22_vs_xi: float
    A11_vs_xi: float
    A22_vs_eta: float


def block_independence(
    compute: Callable[[Any, Any], Array],
    n_x: int,
    xi: Mapping[str, Array],
    gains: ObserverGains,
    xi_other: Mapping[str, Array],
    gains_other: ObserverGains,
) -> BlockIndependence:
    """Theorem 1's independence of the diagonal blocks, from three evaluations of A.

    Args:
        compute: ``(xi, gains) -> A`` ``(2 n_x, 2 n_x)``.
        n_x: State dimension.
        xi: Reference controller parameters (per domain vec H).
        gains: Reference observer gains.
        xi_other: Changed controller parameters.
        gains_other: Changed observer gains.
    """
    A = compute(xi, gains)
    A_eta = compute(xi, gains_other)
    A_xi = compute(xi_other, gains)

    def rel(a: Array, b: Array) -> float:
        return float(np.max(np.abs(a - b))) / _scale(b)

    top, bottom = (slice(0, n_x), slice(0, n_x)), (slice(n_x, None), slice(n_x, None))
    return BlockIndependence(
        A11_vs_eta=rel(A_eta[top], A[top]),
        A22_vs_xi=rel(A_xi[bottom], A[bottom]),
        A11_vs_xi=rel(A_xi[top], A[top]),
        A22_vs_eta=rel(A_eta[bottom], A[bottom]),
    )


def yaw_column_error(block: Array, yaw: int = 0) -> float:
    """``max |block[:, yaw] - e_yaw| / max |block|`` (Proposition 1: zero).

    For ``A11`` in the section chart, ``yaw`` is the yaw's index among the section
    coordinates (unchanged when the eliminated coordinate comes after it).
    """
    e = np.zeros(block.shape[0])
    e[yaw] = 1.0
    return float(np.max(np.abs(block[:, yaw] - e))) / _scale(block)


def yaw_dependence(
    lin: OrbitLinearization, xi: Mapping[str, Array] | None = None, yaw: int = 0
) -> dict[str, float]:
    """Where the yaw enters the tabulated linearization (Proposition 1's hypotheses).

    Returns the largest yaw-column entries, relative to each matrix's size, of the
    open-loop Jacobian ``F_x``, the impact Jacobians ``D - e_yaw``, the measurement
    Jacobian ``C`` (if tabulated) and the feedback ``K(xi) = du/dx``.
    """
    out = {"F_x": 0.0, "D": 0.0, "C": 0.0, "K": 0.0}
    e = np.zeros(lin.model.n_x)
    e[yaw] = 1.0
    for tab in lin.tables:
        out["F_x"] = max(out["F_x"], float(np.max(np.abs(tab.F_x[..., yaw]))) / _scale(tab.F_x))
        out["D"] = max(out["D"], float(np.max(np.abs(tab.D[:, yaw] - e))) / _scale(tab.D))
        if tab.C is not None:
            out["C"] = max(out["C"], float(np.max(np.abs(tab.C[..., yaw]))) / _scale(tab.C))
        H = lin.H(xi, tab.domain)
        if H is not None:
            K = lin.state_factors(tab, H).K
            out["K"] = max(out["K"], float(np.max(np.abs(K[..., yaw]))) / _scale(K))
    return out
