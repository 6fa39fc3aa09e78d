"""Tables of one domain of the orbit at the stage times of a Gauss-Legendre mesh.

:func:`domain_table` evaluates :func:`synth.analysis.orbit_terms.node_terms` at the stage
states of a mesh (from one CVODES run of the nominal orbit, :func:`nominal_solution`),
with the saltation and impact Jacobians at the domain's end (:func:`domain_common`) and
the H-independent fast-block terms of its steps
(:class:`synth.analysis.output_coordinates.FastTerms`). A table is a value: the kernels of
:mod:`synth.analysis.kernels` read it and never cache anything beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis import collocation
from synth.analysis.orbit_terms import node_terms
from synth.analysis.output_coordinates import FastTerms
from synth.analysis.reference import impact_jacobian, saltation_matrix

__all__ = ["NOMINAL_TOL", "DomainTable", "nominal_solution", "domain_common", "domain_table"]

Array = np.ndarray

#: ``reltol = abstol`` of CVODES (Adams) on the nominal orbit at the stage times.
NOMINAL_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class DomainTable:
    """The (H, L)-independent terms of one domain at the stage times of its steps.

    Stage arrays have the leading shape ``(N, s)`` (steps, Gauss stages); every array is
    C-contiguous (the compiled kernel reads them in place).

    Attributes:
        domain: The domain. T: Its duration on the orbit, s.
        edges: Step edges ``(N + 1,)``, s. h: Step lengths ``(N,)``, s.
        x: Nominal state ``(N, s, n_x)``.
        F_x: ``(N, s, n_x, n_x)``. F_u: ``(N, s, n_x, n_u)``. G: ``(N, s, n_q, n_u)``.
        W, Y, Yd: ``(N, s, n_q, n_x)``; Y_edges, Yd_edges: at the edges ``(N + 1, n_q, n_x)``.
        C: Measurement Jacobian ``(N, s, zeta, n_x)`` or ``None``.
        residual: ``max |r|`` over the stage times (rad/s^2; zero on an exact orbit).
        x_start, x_minus: Post- and pre-impact states ``(n_x,)``.
        guard_end: ``|s(x(T))|``, m: how well ``T`` lands on the guard.
        Pi: Saltation matrix ``(n_x, n_x)``. D: Impact Jacobian ``(n_x, n_x)``.
        fast: The fast-block terms of the steps, or ``None`` for a passive model.
    """

    domain: str
    T: float
    edges: Array
    x: Array
    F_x: Array
    F_u: Array
    G: Array
    W: Array
    Y: Array
    Yd: Array
    Y_edges: Array
    Yd_edges: Array
    C: Array | None
    residual: float
    x_start: Array
    x_minus: Array
    guard_end: float
    Pi: Array
    D: Array
    h: Array
    fast: FastTerms | None

    @property
    def steps(self) -> int:
        """Gauss steps N."""
        return self.edges.size - 1


def nominal_solution(field_fn: ca.Function, x0: Array, times: Array, tol: float) -> Array:
    """CVODES (Adams) solution of ``x' = field(x)`` at ``times`` ``(len, n_x)``."""
    xs = ca.MX.sym("x", x0.size)
    integ = ca.integrator(
        "nominal",
        "cvodes",
        {"x": xs, "ode": field_fn(xs)},
        0.0,
        [float(t) for t in times],
        {
            "abstol": tol,
            "reltol": tol,
            "linear_multistep_method": "adams",
            "nonlinear_solver_iteration": "functional",
            "max_num_steps": 1000000,
        },
    )
    return np.asarray(integ(x0=x0)["xf"]).T


def domain_common(
    model: GeneratedModel, controller: Any, domain: str, T: float, x_edges: Array
) -> dict[str, Any]:
    """Terms at the step edges ``x_edges`` ``(N + 1, n_x)`` of the fine grid."""
    ends = node_terms(model, controller, domain, None, x_edges)
    x_start, x_minus = x_edges[0], x_edges[-1]
    common: dict[str, Any] = {
        "T": T,
        "x_start": x_start,
        "x_minus": x_minus,
        "guard_end": abs(float(model.guard(domain, x_minus)[0])),
        "Pi": saltation_matrix(ends["f"][-1], model.guard_gradient(domain, x_minus)),
        "D": impact_jacobian(model, domain, x_minus),
    }
    z = np.zeros((x_edges.shape[0], model.n_q, model.n_x))
    common["Y_edges"] = ends.get("Y", z)
    common["Yd_edges"] = ends.get("Yd", z)
    return common


def domain_table(
    model: GeneratedModel,
    controller: Any,
    domain: str,
    measurement: Any,
    edges: Array,
    xs: Array,
    common: dict[str, Any],
    stride: int,
) -> DomainTable:
    """Table on ``edges`` (every ``stride``-th fine edge) from the states at its stages."""
    steps = edges.size - 1
    terms = node_terms(model, controller, domain, measurement, xs)

    def grid(a: Array) -> Array:
        return np.ascontiguousarray(a.reshape(steps, collocation.GAUSS_STAGES, *a.shape[1:]))

    n, nq, m = model.n_x, model.n_q, model.n_u
    F_x = grid(terms["F_x"])
    shape = F_x.shape[:2]
    zero = np.zeros((*shape, nq, n))
    fields = dict(common)
    fields["Y_edges"] = np.ascontiguousarray(common["Y_edges"][::stride])
    fields["Yd_edges"] = np.ascontiguousarray(common["Yd_edges"][::stride])
    h = np.diff(edges)
    return DomainTable(
        domain=domain,
        edges=edges,
        x=grid(xs),
        F_x=F_x,
        F_u=grid(terms["F_u"]) if "F_u" in terms else np.zeros((*shape, n, m)),
        G=grid(terms["G"]) if "G" in terms else np.zeros((*shape, nq, m)),
        W=grid(terms["W"]) if "W" in terms else zero,
        Y=grid(terms["Y"]) if "Y" in terms else zero,
        Yd=grid(terms["Yd"]) if "Yd" in terms else zero,
        C=grid(terms["C"]) if "C" in terms else None,
        residual=float(np.max(np.abs(terms["r"]))) if "r" in terms else 0.0,
        h=h,
        fast=None if controller is None else FastTerms.of(controller.gains, m, h),
        **fields,
    )
