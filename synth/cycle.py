"""The hybrid cycle of a walking model: its domains, post-impact section and stride mirror.

A model's domains form a directed cycle ``v_0 -> v_1 -> ... -> v_0`` (paper eq. 1):
``R -> L`` for ``biped3d``, the single ``stance`` for ``fivelink`` and the compass, whose
impact relabels the legs. A gait is stored for the first domain ``v_0`` and its other
steps are left/right mirror images of it, so four things are defined once here and used
by the simulator, the gait optimization, the orbit, the analysis and the design:

- :func:`domain_cycle`: the domains visited from ``v_0`` until it recurs;
- :class:`Section`: a chart of the post-impact surface ``{s_v0(q) = 0}``;
- :func:`stride_mirror`: ``S_x`` with ``Delta(x(T)) = S_x x(0)`` on a symmetric gait
  (the half-stride map is ``S_x^-1 Delta``);
- :func:`curves_for_cycle` / :func:`xi_for_cycle`: the first domain's phase curve
  ``q*(tau)`` and output matrix ``H`` with their mirror images on alternate domains
  (``q*_L = S q*_R``, ``H_L = S_u H_R S``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import PhaseCurve, mirror_output_matrix
from synth.errors import FixedPointNotConverged, InvalidInput

__all__ = [
    "Section",
    "curves_for_cycle",
    "domain_cycle",
    "stride_mirror",
    "xi_for_cycle",
]

Array = np.ndarray


def domain_cycle(model: Any, domain: str) -> list[str]:
    """The domains visited from ``domain`` until it recurs, e.g. ``["R", "L"]``."""
    cycle = [domain]
    nxt = model.next_domain(domain)
    while nxt != domain:
        if nxt in cycle or len(cycle) > len(model.domains):
            raise InvalidInput(f"{model.name}: domain {domain!r} is not on a cycle ({cycle})")
        cycle.append(nxt)
        nxt = model.next_domain(nxt)
    return cycle


def stride_mirror(model: GeneratedModel, domain: str) -> np.ndarray:
    """State map S_x taking the post-impact state of the next domain back to ``domain``.

    Two-domain symmetric gaits: blockdiag(S, S) with S the coordinate mirror. One-domain
    models: the identity (their impact map already swaps the legs).
    """
    if model.next_domain(domain) == domain:
        return np.eye(model.n_x)
    if model.symmetry is None:
        raise InvalidInput(f"{model.name}: two domains but no symmetry map for a half stride")
    S = model.symmetry
    return np.block([[S, np.zeros_like(S)], [np.zeros_like(S), S]])


def curves_for_cycle(
    model: GeneratedModel, domain: str, curve: PhaseCurve
) -> dict[str, PhaseCurve]:
    """The first domain's curve and its mirror images for the rest of the cycle."""
    curves = {}
    for k, d in enumerate(domain_cycle(model, domain)):
        curves[d] = (
            curve if k % 2 == 0 or model.symmetry is None else curve.mirrored(model.symmetry)
        )
    return curves


def xi_for_cycle(model: GeneratedModel, domain: str, H: np.ndarray) -> dict[str, np.ndarray]:
    """``xi = vec H`` of each domain of the cycle from ``domain``, ``H`` ``(n_u, n_q)``.

    Alternate domains get the left/right mirror of ``H`` (as :func:`curves_for_cycle`).
    """
    xi = {}
    for k, d in enumerate(domain_cycle(model, domain)):
        Hd = (
            H
            if k % 2 == 0 or model.symmetry is None
            else mirror_output_matrix(H, model.symmetry, model.B)
        )
        xi[d] = Hd.ravel(order="F")
    return xi


@dataclass(frozen=True)
class Section:
    """Chart of the post-impact surface ``{s_domain(q) = 0}`` eliminating ``q[dependent]``.

    Attributes:
        model: The ``GeneratedModel``.
        domain: Domain whose guard defines the surface (the cycle's first domain).
        dependent: Index ``j`` of the eliminated position coordinate.
        q_ref: Starting value (rad) of the scalar Newton solve for ``q_j``; selects the
            branch of ``s = 0``.
    """

    model: Any
    domain: str
    dependent: int
    q_ref: float

    @classmethod
    def at(cls, model: Any, domain: str, x: Any, dependent: int | None = None) -> Section:
        """Section through (near) ``x``; ``dependent`` defaults to argmax ``|ds/dq_j|``."""
        q = np.asarray(x, dtype=float)[: model.n_q]
        if dependent is None:
            dependent = int(np.argmax(np.abs(model.J_swing(domain, q)[2])))
        return cls(model, domain, dependent, float(q[dependent]))

    def index(self, k: int) -> int:
        """Where state coordinate ``k`` sits among the section coordinates (``z``, A11).

        Raises:
            ValueError: ``k`` is the eliminated coordinate.
        """
        if k == self.dependent:
            raise ValueError(f"coordinate {k} is the section's dependent coordinate")
        return k if k < self.dependent else k - 1

    def coords(self, x: Any) -> Array:
        """Section coordinates ``z`` ``(n_x - 1,)``: ``x`` without ``q[dependent]``."""
        return np.delete(np.asarray(x, dtype=float), self.dependent)

    def state(self, z: Any) -> Array:
        """The state ``(n_x,)`` on the surface with section coordinates ``z``."""
        j, model = self.dependent, self.model
        x = np.insert(np.asarray(z, dtype=float), j, self.q_ref)
        for _ in range(50):
            s, _ = model.guard(self.domain, x)
            ds = model.J_swing(self.domain, x[: model.n_q])[2, j]
            if ds == 0.0:
                break
            step = s / ds
            x[j] -= step
            if abs(step) <= 1e-15 * max(1.0, abs(x[j])):
                return x
        raise FixedPointNotConverged(
            f"{model.name}: cannot solve s(q) = 0 for {model.coordinates[j]} at z = {z}"
        )

    def tangent(self, x: Any) -> Array:
        """``d state / d z`` at ``x`` on the surface, ``(n_x, n_x - 1)``."""
        model, j = self.model, self.dependent
        x = np.asarray(x, dtype=float)
        grad = model.J_swing(self.domain, x[: model.n_q])[2]
        B = np.insert(np.eye(x.size - 1), j, 0.0, axis=0)
        for i in range(model.n_q):
            if i != j:
                B[j, i if i < j else i - 1] = -grad[i] / grad[j]
        return B
