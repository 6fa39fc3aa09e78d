r"""First-order sensitivities of Theorem 1's blocks (paper eqs. 35-36).

``A11(xi + dxi) ~ A11(xi) + sum_k dxi_k dA11/dxi_k`` and ``A22(eta + deta) ~ A22(eta) +
sum_k deta_k dA22/deta_k``, for every controller parameter (xi = vec H per domain) and
every observer parameter (eta = (vec L0, eps) per domain, L = L0 / eps), computed by
forward differentiation of the variational integration of
:class:`synth.analysis.linearization.OrbitLinearization` (exact derivatives of the computed
``A11`` and ``A22``; no finite differences).

Each domain's ``dPhi/dH`` arrives as rank-structured pieces ``sum_c alpha_c[:, a]
beta_c[b, :]`` (:meth:`~synth.analysis.linearization.OrbitLinearization.state_derivative`); the
chain ``P = prod_v D_v Pi_v Phi_v`` and the section chart fold into ``alpha`` (on the
left) and ``beta`` (on the right), and the linearization's kernel contracts the pieces
into the ``(n_params, rows, cols)`` tensor
(:meth:`synth.analysis.kernels.Kernel.contract`). The parameters of the given point are
fitted by the kernel's least squares (:meth:`~synth.analysis.kernels.Kernel.least_squares`)
and checked (``PARAMETER_FIT_TOL``).

**Parameters.** With the left/right symmetry of a two-domain gait, the second domain's
parameters are fixed linear images of the first's (``H_L = S_u H_R S``,
:func:`synth.control.virtual_constraints.mirror_output_matrix`; ``L0_L = S_x L0_R S_y`` with
``S_y`` the measurement mirror, ``eps_L = eps_R``), so biped3d has 54 controller and
271 observer parameters. :func:`controller_parameter_maps` and
:func:`observer_parameter_maps` give the linear maps ``p_v = Pi_v theta``; pass
``symmetric=False`` for independent domains.

**Gauge.** The closed loop of eq. (7) is unchanged by ``H -> T H`` for any invertible
``T`` (the same outputs, recombined), so ``dA11/dxi`` vanishes along ``m^2`` directions
at every xi (e.g. adding an actuated column of ``H0 = B^T`` to another row): 36 of
biped3d's 54. With one degree of underactuation (fivelink) every direction is of this
kind: ``dA11/dxi = 0`` identically.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis.linearization import OrbitLinearization, domain_product
from synth.control.observer import MeasurementModel, ObserverGains
from synth.control.virtual_constraints import mirror_output_matrix
from synth.cycle import domain_cycle
from synth.errors import InvalidInput
from synth.threads import one_blas_thread

__all__ = [
    "MIRROR_TOL",
    "PARAMETER_FIT_TOL",
    "Sensitivity",
    "measurement_mirror",
    "controller_parameter_maps",
    "observer_parameter_maps",
    "observer_gains",
    "controller_sensitivity",
    "observer_sensitivity",
]

Array = np.ndarray

#: ``max |h(S q) - S_y h(q)|`` (rad) below which ``S_y`` is accepted as the measurement
#: mirror (the fit is exact up to round-off when the mirror exists).
MIRROR_TOL = 1e-9
#: Largest misfit ``max |Pi theta - p|`` (relative to ``max(1, |p|)``) of the given
#: per-domain parameters by one parameter vector (round-off when they are consistent).
PARAMETER_FIT_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Sensitivity:
    """A block and its first-order sensitivities.

    Attributes:
        value: The block (``A11`` ``(n_x - 1, n_x - 1)`` or ``A22`` ``(n_x, n_x)``).
        derivatives: ``(n_params, *value.shape)``: ``d value / d theta_k``.
        parameters: The parameter vector ``theta`` ``(n_params,)`` at which they hold.
        maps: Per domain, the ``(n_domain_params, n_params)`` map ``p_v = Pi_v theta``.
    """

    value: Array
    derivatives: Array
    parameters: Array
    maps: dict[str, Array]

    def first_order(self, delta: Array) -> Array:
        """``value + sum_k delta_k derivatives[k]`` (eq. 35)."""
        return self.value + np.tensordot(np.asarray(delta, dtype=float), self.derivatives, 1)


# ---------------------------------------------------------------- parameter maps
def measurement_mirror(
    model: GeneratedModel, measurement: MeasurementModel, samples: int = 40, seed: int = 0
) -> Array | None:
    """Signed permutation ``S_y`` with ``h(S_x x) = S_y h(x)`` for the mirror ``S_x = diag(S, S)``.

    Each mirrored output ``h_i(S_x x)`` is matched, on seeded states within 0.3 rad (rad/s)
    of zero, to an output ``+-h_j(x)`` to ``MIRROR_TOL`` (mirroring swaps left and right
    bodies and flips two of the three angles, and the yaw rate). Outputs that coincide as
    functions (a tibia's yaw and roll equal its femur's: the knee only pitches) are matched
    in order, any choice being exact. Returns None without a symmetry or a complete
    matching.
    """
    if model.symmetry is None:
        return None
    h = measurement.function(model)
    rng = np.random.default_rng(seed)
    xs = rng.uniform(-0.3, 0.3, size=(samples, model.n_x))
    S_x = np.kron(np.eye(2), model.symmetry)
    Y0 = np.array([np.asarray(h(x)).ravel() for x in xs]).T
    Y1 = np.array([np.asarray(h(S_x @ x)).ravel() for x in xs]).T
    size = Y0.shape[0]
    S_y = np.zeros((size, size))
    used: set[int] = set()
    for i in range(size):
        for j in range(size):
            if j in used:
                continue
            sign = next(
                (sg for sg in (1.0, -1.0) if np.max(np.abs(Y1[i] - sg * Y0[j])) <= MIRROR_TOL),
                None,
            )
            if sign is not None:
                S_y[i, j] = sign
                used.add(j)
                break
        else:
            return None
    return S_y


def controller_parameter_maps(
    model: GeneratedModel, domain: str | None = None, symmetric: bool = True
) -> dict[str, Array]:
    """Per domain ``Pi_v`` ``(n_u n_q, n_theta)`` with ``xi_v = Pi_v theta``.

    Symmetric (two domains, ``model.symmetry``): ``theta = xi`` of the first domain and
    ``xi_second = (S^T (x) S_u) theta`` (``vec(S_u H S)``, column-major vec), so
    ``n_theta = n_u n_q``. Otherwise ``theta`` stacks every domain's xi.
    """
    cycle = domain_cycle(model, model.domains[0] if domain is None else domain)
    size = model.n_u * model.n_q
    if symmetric and len(cycle) == 2 and model.symmetry is not None:
        basis = np.eye(size)
        m, n = model.n_u, model.n_q
        mirrored = np.column_stack(
            [
                mirror_output_matrix(e.reshape(m, n, order="F"), model.symmetry, model.B).ravel(
                    order="F"
                )
                for e in basis.T
            ]
        )
        return {cycle[0]: basis, cycle[1]: mirrored}
    return _stacked(cycle, size)


def observer_parameter_maps(
    model: GeneratedModel,
    measurement: MeasurementModel,
    domain: str | None = None,
    symmetric: bool = True,
) -> dict[str, Array]:
    """Per domain ``Pi_v`` ``(n_x zeta + 1, n_eta)`` with ``(vec L0_v, eps_v) = Pi_v eta``.

    Symmetric (two domains and a :func:`measurement_mirror`): ``eta`` is the first
    domain's, ``L0_second = S_x L0 S_y`` and ``eps_second = eps``: ``n_eta = n_x zeta + 1``
    (271 for biped3d's 15 IMU angles). Otherwise ``eta`` stacks every domain's.
    """
    cycle = domain_cycle(model, model.domains[0] if domain is None else domain)
    n, zeta = model.n_x, measurement.size
    size = n * zeta + 1
    S_y = measurement_mirror(model, measurement) if symmetric else None
    if symmetric and len(cycle) == 2 and S_y is not None:
        S = model.symmetry
        S_x = np.block([[S, np.zeros_like(S)], [np.zeros_like(S), S]])
        second = np.zeros((size, size))
        second[:-1, :-1] = np.kron(S_y.T, S_x)  # vec(S_x L0 S_y) = (S_y^T (x) S_x) vec L0
        second[-1, -1] = 1.0
        return {cycle[0]: np.eye(size), cycle[1]: second}
    return _stacked(cycle, size)


def observer_gains(eta: Array, maps: Mapping[str, Array], n_x: int, zeta: int) -> ObserverGains:
    """The observer gains ``(L0, eps)`` of every domain from the parameters ``eta``.

    ``(vec L0_v, eps_v) = Pi_v eta`` with ``Pi_v = maps[v]``; ``L0_v`` is ``(n_x, zeta)``.
    """
    L0, eps = {}, {}
    for d, Pi in maps.items():
        p = Pi @ np.asarray(eta, dtype=float)
        L0[d] = p[:-1].reshape(n_x, zeta, order="F")
        eps[d] = float(p[-1])
    return ObserverGains(L0, eps)


def _stacked(cycle: list[str], size: int) -> dict[str, Array]:
    total = size * len(cycle)
    return {d: np.eye(total)[k * size : (k + 1) * size] for k, d in enumerate(cycle)}


# ---------------------------------------------------------------- sensitivities
@one_blas_thread
def controller_sensitivity(
    lin: OrbitLinearization,
    xi: Mapping[str, Array] | None = None,
    maps: Mapping[str, Array] | None = None,
) -> Sensitivity:
    """``A11(xi)`` and ``dA11/dtheta`` ``(n_theta, n_x - 1, n_x - 1)`` (eq. 35).

    Args:
        lin: The tabulated orbit (with a controller); its kernel computes.
        xi: Per domain ``vec H_v``; default the controller's.
        maps: :func:`controller_parameter_maps` (default: symmetric where possible).

    Raises:
        ValueError: A passive model, or output matrices that ``maps`` cannot represent.
    """
    if lin.controller is None:
        raise InvalidInput(f"{lin.model.name}: a passive model has no controller parameters")
    maps = dict(maps) if maps is not None else controller_parameter_maps(lin.model, lin.domains[0])
    source = lin.controller.xi if xi is None else xi
    values = {d: np.ravel(source[d]) for d in lin.domains}
    theta = _fit_parameters(lin, values, maps, "output matrices H")
    states = [lin.state_factors(tab, lin.H(xi, tab.domain)) for tab in lin.tables]
    factors = [tab.D @ tab.Pi @ st.Phi for tab, st in zip(lin.tables, states, strict=True)]
    P = domain_product(factors)
    j = lin.section.dependent
    chart = lin.section.tangent(lin.x0)
    n_theta = next(iter(maps.values())).shape[1]
    total = np.zeros((n_theta, P.shape[0] - 1, chart.shape[1]))
    for v, (tab, st) in enumerate(zip(lin.tables, states, strict=True)):
        left = domain_product(factors[v + 1 :], P.shape[0]) @ tab.D @ tab.Pi
        right = domain_product(factors[:v], P.shape[0]) @ chart
        alpha, beta = lin.state_derivative(tab, st)
        per_xi = lin.kernel.contract(alpha, beta, np.delete(left, j, axis=0), right)
        total += np.tensordot(maps[tab.domain].T, per_xi, 1)
    return Sensitivity(lin.reduce(P), total, theta, maps)


@one_blas_thread
def observer_sensitivity(
    lin: OrbitLinearization,
    gains: ObserverGains,
    maps: Mapping[str, Array] | None = None,
) -> Sensitivity:
    """``A22(eta)`` and ``dA22/deta`` ``(n_eta, n_x, n_x)`` (eq. 36), L = L0 / eps.

    Args:
        lin: The tabulated orbit, prepared with the measurement model; its kernel computes.
        gains: The observer gains ``(L0_v, eps_v)`` at which the derivatives are taken.
        maps: :func:`observer_parameter_maps` (default: symmetric where possible).

    Raises:
        ValueError: No measurement model, or gains that ``maps`` cannot represent.
    """
    if lin.measurement is None:
        raise InvalidInput(f"{lin.model.name}: the orbit was tabulated without a measurement model")
    if maps is None:
        maps = observer_parameter_maps(lin.model, lin.measurement, lin.domains[0])
    maps = dict(maps)
    eta = {d: gains.eta(d) for d in lin.domains}
    theta = _fit_parameters(lin, eta, maps, "observer gains (L0, eps)")
    L = {d: gains.L(d) for d in lin.domains}
    errors = [lin.error_factors(tab, L[tab.domain]) for tab in lin.tables]
    factors = [tab.D @ er.Phi for tab, er in zip(lin.tables, errors, strict=True)]
    A22 = domain_product(factors)
    n = A22.shape[0]
    n_eta = next(iter(maps.values())).shape[1]
    total = np.zeros((n_eta, n, n))
    for v, (tab, er) in enumerate(zip(lin.tables, errors, strict=True)):
        left = domain_product(factors[v + 1 :], n) @ tab.D
        right = domain_product(factors[:v], n)
        alpha, beta = lin.error_derivative(tab, er)
        per_L = lin.kernel.contract(alpha, beta, left, right)  # d/d vec(L), column-major
        e = gains.eps[tab.domain]
        per_eta = np.concatenate(
            [per_L / e, -np.tensordot(L[tab.domain].ravel(order="F"), per_L, 1)[None] / e]
        )
        total += np.tensordot(maps[tab.domain].T, per_eta, 1)
    return Sensitivity(A22, total, theta, maps)


def _fit_parameters(
    lin: OrbitLinearization, values: Mapping[str, Array], maps: Mapping[str, Array], kind: str
) -> Array:
    """``theta`` with ``Pi_v theta`` equal to the given per-domain parameters.

    By the kernel's least squares (:meth:`synth.analysis.kernels.Kernel.least_squares`).

    Raises:
        ValueError: No such ``theta`` (e.g. gains that are not left/right mirrors under
            symmetric maps): the derivatives along ``maps`` would not be those of the
            given point.
    """
    Pi = np.vstack([maps[d] for d in values])
    p = np.concatenate([values[d] for d in values])
    theta = lin.kernel.least_squares(Pi, p)
    residual = float(np.max(np.abs(Pi @ theta - p)))
    if residual > PARAMETER_FIT_TOL * max(1.0, float(np.max(np.abs(p)))):
        raise InvalidInput(
            f"{lin.model.name}: the {kind} of the domains are not one parameter vector under "
            f"these maps (residual {residual:.1e}); mirror them or pass maps with symmetric=False"
        )
    return theta
