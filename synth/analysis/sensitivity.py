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
left) and ``beta`` (on the right), and one matrix product contracts the pieces into the
``(n_params, rows, cols)`` tensor.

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
from typing import Any

import numpy as np
from scipy.linalg import lapack

from synth.analysis.linearization import OrbitLinearization, domain_product, one_blas_thread
from synth.control.observer import ObserverGains
from synth.control.virtual_constraints import mirror_output_matrix
from synth.cycle import domain_cycle
from synth.errors import InvalidInput

__all__ = [
    "MIRROR_TOL",
    "PARAMETER_FIT_TOL",
    "GRAM_MAX_COND",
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
#: Largest condition number (1-norm estimate) of the Gram matrix ``Pi^T Pi`` of the
#: stacked parameter maps for which ``theta`` comes from the normal equations by Cholesky
#: (``cond(Pi)^2``: theta to ~1e4 eps relative, below the fit check); past it, and for a
#: singular Gram matrix, the SVD least squares. The symmetric maps have ``Pi^T Pi = 2 I``.
GRAM_MAX_COND = 1e4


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
    model: Any, measurement: Any, samples: int = 40, seed: int = 0
) -> Array | None:
    """Signed permutation ``S_y`` with ``h(S q) = S_y h(q)`` for the coordinate mirror ``S``.

    Each mirrored output ``h_i(S q)`` is matched, on seeded configurations within 0.3 rad
    of zero, to an output ``+-h_j(q)`` to ``MIRROR_TOL`` (mirroring swaps left and right
    bodies and flips two of the three angles). Outputs that coincide as functions (a
    tibia's yaw and roll equal its femur's: the knee only pitches) are matched in order,
    any choice being exact. Returns None without a symmetry or a complete matching.
    """
    if model.symmetry is None:
        return None
    h = measurement.function(model)
    rng = np.random.default_rng(seed)
    qs = rng.uniform(-0.3, 0.3, size=(samples, model.n_q))
    Y0 = np.array([np.asarray(h(q)).ravel() for q in qs]).T
    Y1 = np.array([np.asarray(h(model.symmetry @ q)).ravel() for q in qs]).T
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
    model: Any, domain: str | None = None, symmetric: bool = True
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
    model: Any, measurement: Any, domain: str | None = None, symmetric: bool = True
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
def _contract(alpha: Array, beta: Array) -> Array:
    """``D[b * a_dim + a] = sum_c alpha[c][:, a] beta[c][b, :]`` ``(a_dim b_dim, r, s)``."""
    c, r, a_dim = alpha.shape
    _, b_dim, s = beta.shape
    X = alpha.reshape(c, r * a_dim).T @ beta.reshape(c, b_dim * s)
    return X.reshape(r, a_dim, b_dim, s).transpose(2, 1, 0, 3).reshape(b_dim * a_dim, r, s)


def _contract_folded(alpha: Array, beta: Array, left: Array, right: Array) -> Array:
    """:func:`_contract` of ``left @ alpha_c`` and ``beta_c @ right``.

    ``left`` ``(r, n)`` and ``right`` ``(n, s)`` multiply all pieces at once (one matrix
    product each instead of one per piece); equal to folding each piece to round-off.
    """
    c, _, a_dim = alpha.shape
    _, b_dim, n = beta.shape
    r, s = left.shape[0], right.shape[1]
    La = np.tensordot(alpha, left, axes=(1, 1))  # (c, a, r)
    Br = beta.reshape(c * b_dim, n) @ right  # (c b, s)
    X = La.reshape(c, a_dim * r).T @ Br.reshape(c, b_dim * s)
    return X.reshape(a_dim, r, b_dim, s).transpose(2, 0, 1, 3).reshape(b_dim * a_dim, r, s)


@one_blas_thread
def controller_sensitivity(
    lin: OrbitLinearization,
    xi: Mapping[str, Array] | None = None,
    maps: Mapping[str, Array] | None = None,
    reference: bool = False,
) -> Sensitivity:
    """``A11(xi)`` and ``dA11/dtheta`` ``(n_theta, n_x - 1, n_x - 1)`` (eq. 35).

    Args:
        lin: The tabulated orbit (with a controller).
        xi: Per domain ``vec H_v``; default the controller's.
        maps: :func:`controller_parameter_maps` (default: symmetric where possible).
        reference: Use the previous kernel of
            :meth:`~synth.analysis.linearization.OrbitLinearization.state_factors` (the
            benchmark's reference; equal to round-off).

    Raises:
        ValueError: A passive model, or output matrices that ``maps`` cannot represent.
    """
    if lin.controller is None:
        raise InvalidInput(f"{lin.model.name}: a passive model has no controller parameters")
    maps = dict(maps) if maps is not None else controller_parameter_maps(lin.model, lin.domains[0])
    theta = _parameters(lin, xi, maps, reference)
    states = [lin.state_factors(tab, lin.H(xi, tab.domain), None, reference) for tab in lin.tables]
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
        if reference:
            per_xi = _contract(np.delete(left @ alpha, j, axis=1), beta @ right)
        else:
            per_xi = _contract_folded(alpha, beta, np.delete(left, j, axis=0), right)
        total += np.tensordot(maps[tab.domain].T, per_xi, 1)
    return Sensitivity(lin.reduce(P), total, theta, maps)


@one_blas_thread
def observer_sensitivity(
    lin: OrbitLinearization,
    gains: ObserverGains,
    maps: Mapping[str, Array] | None = None,
    reference: bool = False,
) -> Sensitivity:
    """``A22(eta)`` and ``dA22/deta`` ``(n_eta, n_x, n_x)`` (eq. 36), L = L0 / eps.

    Args:
        lin: The tabulated orbit, prepared with the measurement model.
        gains: The observer gains ``(L0_v, eps_v)`` at which the derivatives are taken.
        maps: :func:`observer_parameter_maps` (default: symmetric where possible).
        reference: Use the previous kernel of
            :meth:`~synth.analysis.linearization.OrbitLinearization.error_factors`.

    Raises:
        ValueError: No measurement model, or gains that ``maps`` cannot represent.
    """
    if lin.measurement is None:
        raise InvalidInput(f"{lin.model.name}: the orbit was tabulated without a measurement model")
    if maps is None:
        maps = observer_parameter_maps(lin.model, lin.measurement, lin.domains[0])
    maps = dict(maps)
    eta = {d: gains.eta(d) for d in lin.domains}
    theta = _least_squares_parameters(
        eta, maps, lin.model.name, "observer gains (L0, eps)", reference
    )
    L = {d: gains.L(d) for d in lin.domains}
    errors = [lin.error_factors(tab, L[tab.domain], reference) for tab in lin.tables]
    factors = [tab.D @ er.Phi for tab, er in zip(lin.tables, errors, strict=True)]
    A22 = domain_product(factors)
    n = A22.shape[0]
    n_eta = next(iter(maps.values())).shape[1]
    total = np.zeros((n_eta, n, n))
    for v, (tab, er) in enumerate(zip(lin.tables, errors, strict=True)):
        left = domain_product(factors[v + 1 :], n) @ tab.D
        right = domain_product(factors[:v], n)
        alpha, beta = lin.error_derivative(tab, er)
        if reference:
            per_L = _contract(left @ alpha, beta @ right)  # d/d vec(L), column-major
        else:
            per_L = _contract_folded(alpha, beta, left, right)
        e = gains.eps[tab.domain]
        per_eta = np.concatenate(
            [per_L / e, -np.tensordot(L[tab.domain].ravel(order="F"), per_L, 1)[None] / e]
        )
        total += np.tensordot(maps[tab.domain].T, per_eta, 1)
    return Sensitivity(A22, total, theta, maps)


def _parameters(
    lin: OrbitLinearization,
    xi: Mapping[str, Array] | None,
    maps: Mapping[str, Array],
    reference: bool = False,
) -> Array:
    source = lin.controller.xi if xi is None else xi
    values = {d: np.ravel(source[d]) for d in lin.domains}
    return _least_squares_parameters(values, maps, lin.model.name, "output matrices H", reference)


def _least_squares_parameters(
    values: Mapping[str, Array],
    maps: Mapping[str, Array],
    model: str,
    kind: str,
    reference: bool = False,
) -> Array:
    """``theta`` with ``Pi_v theta`` equal to the given per-domain parameters.

    By the normal equations where they are well conditioned (``GRAM_MAX_COND``; a tenth
    of the SVD's time for biped3d's 542 x 271 maps), else (and for ``reference``, the
    previous kernel's way) by ``np.linalg.lstsq``.

    Raises:
        ValueError: No such ``theta`` (e.g. gains that are not left/right mirrors under
            symmetric maps): the derivatives along ``maps`` would not be those of the
            given point.
    """
    Pi = np.vstack([maps[d] for d in values])
    p = np.concatenate([values[d] for d in values])
    theta = None if reference else _normal_equations(Pi, p)
    if theta is None:
        theta = np.linalg.lstsq(Pi, p, rcond=None)[0]
    residual = float(np.max(np.abs(Pi @ theta - p)))
    if residual > PARAMETER_FIT_TOL * max(1.0, float(np.max(np.abs(p)))):
        raise InvalidInput(
            f"{model}: the {kind} of the domains are not one parameter vector under these "
            f"maps (residual {residual:.1e}); mirror them or pass maps with symmetric=False"
        )
    return theta


def _normal_equations(Pi: Array, p: Array) -> Array | None:
    """``(Pi^T Pi)^-1 Pi^T p`` by Cholesky, or None if ``cond(Pi^T Pi) > GRAM_MAX_COND``."""
    G = Pi.T @ Pi
    factor, info = lapack.dpotrf(G)
    if info != 0:
        return None
    rcond, info = lapack.dpocon(factor, float(np.max(np.sum(np.abs(G), axis=0))))
    if info != 0 or not rcond * GRAM_MAX_COND >= 1.0:
        return None
    theta, info = lapack.dpotrs(factor, (Pi.T @ p)[:, None])
    return theta[:, 0] if info == 0 else None
