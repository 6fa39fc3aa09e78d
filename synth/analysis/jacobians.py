"""Result types of Poincaré-map Jacobians, shared by the collocation and reference routes.

One type per concept, each carrying its spectrum: :class:`StateJacobian` (``A11`` of the
state-feedback or passive loop), :class:`ErrorJacobian` (``A22`` of the observer error)
and :class:`AugmentedJacobian` (Theorem 1's ``A`` with both blocks). Eigenvalues are
ordered by decreasing modulus (:func:`synth.spectra.by_modulus`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from synth.cycle import Section
from synth.spectra import eigenvalues

__all__ = ["StateJacobian", "ErrorJacobian", "AugmentedJacobian"]

Array = np.ndarray


@dataclass(frozen=True, eq=False)
class StateJacobian:
    """``A11`` of the state-feedback (or passive) loop at one xi.

    Attributes:
        P: Full-state Jacobian ``dP/dx`` at ``x0`` ``(n_x, n_x)``.
        A11: Section chart ``(n_x - 1, n_x - 1)`` (``z = x`` without
            ``q[section.dependent]``).
        section: The chart of the post-impact surface at ``x0``.
        x0: The fixed point (post-impact state of the first domain) ``(n_x,)``.
        domains: The cycle, in order. step_times: ``T_v`` of each domain, s.
        factors: ``M_v = D_v Pi_v Phi11_v(T_v)`` of each domain ``(n_x, n_x)``.
        error_estimate: Collocation route: Richardson estimate of the relative error of
            ``P``, NaN when not asked for. Reference route: NaN.
        end_error: Reference route: ``max |x(T_v) - x-_v|`` against the event-located
            nominal step (rad, rad/s) or, with given step times, ``max |s(x(T_v))|`` (m).
            Collocation route: NaN.
    """

    P: Array
    A11: Array
    section: Section
    x0: Array
    domains: tuple[str, ...]
    step_times: tuple[float, ...]
    factors: tuple[Array, ...]
    error_estimate: float = float("nan")
    end_error: float = float("nan")

    @cached_property
    def eigenvalues(self) -> Array:
        """Eigenvalues of ``A11`` by decreasing modulus."""
        return eigenvalues(self.A11)

    @cached_property
    def spectral_radius(self) -> float:
        """``max |eig(A11)|``."""
        return float(np.abs(self.eigenvalues[0]))


@dataclass(frozen=True, eq=False)
class ErrorJacobian:
    """``A22 = prod_v D_v Phi22_v(T_v)`` ``(n_x, n_x)`` of the observer error at one gain.

    Attributes:
        A22: The Jacobian. factors: ``D_v Phi22_v`` of each domain.
        error_estimate: Collocation route: Richardson estimate (relative), NaN when not
            asked for or from the reference route.
    """

    A22: Array
    factors: tuple[Array, ...]
    error_estimate: float = float("nan")

    @cached_property
    def eigenvalues(self) -> Array:
        """Eigenvalues of ``A22`` by decreasing modulus."""
        return eigenvalues(self.A22)

    @cached_property
    def spectral_radius(self) -> float:
        """``max |eig(A22)|``."""
        return float(np.abs(self.eigenvalues[0]))


@dataclass(frozen=True, eq=False)
class AugmentedJacobian:
    """Theorem 1's ``A`` of the observer-based loop at one (xi, observer gain).

    Attributes:
        A: ``(2 n_x, 2 n_x)`` in ``(x, e)``: ``[[P, A12], [0, A22]]``.
        A_reduced: ``(2 n_x - 1, 2 n_x - 1)`` in ``(z, e)``: ``[[A11, A12_z], [0, A22]]``.
        A12: Full-state coupling block ``(n_x, n_x)``.
        state: The state-feedback block (``A11`` and its spectrum).
        error: The error block (``A22`` and its spectrum).
    """

    A: Array
    A_reduced: Array
    A12: Array
    state: StateJacobian
    error: ErrorJacobian

    @property
    def A11(self) -> Array:
        """``A11`` ``(n_x - 1, n_x - 1)``, the section chart of ``state``."""
        return self.state.A11

    @property
    def A22(self) -> Array:
        """``A22`` ``(n_x, n_x)``."""
        return self.error.A22

    @cached_property
    def eigenvalues(self) -> Array:
        """Eigenvalues of ``A_reduced`` by decreasing modulus."""
        return eigenvalues(self.A_reduced)

    @cached_property
    def spectral_radius(self) -> float:
        """``max |eig(A_reduced)|`` (= the larger of the two blocks' radii)."""
        return float(np.abs(self.eigenvalues[0]))
