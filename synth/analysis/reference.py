r"""Analytic Jacobian of the Poincare map: variational equations and saltation matrices.

Paper eqs. (18)-(34) (Akbari Hamed & Gregg, Theorem 1), in this package's convention of a
**post-impact** section (:mod:`synth.sim.poincare_map`): for the domain cycle
``v_1 -> v_2 -> ... -> v_N -> v_1`` and a post-impact state ``x`` of ``v_1``,

    P(x) = Delta_vN(phi_vN(T_vN, ...Delta_v1(phi_v1(T_v1(x), x))...)),

so at the fixed point ``x*`` the chain rule gives (later domains on the left)

    DP = M_vN ... M_v2 M_v1,    M_v = D_v Pi_v Phi_v(T_v),

with, for each domain ``v`` of the nominal cycle started at its post-impact state
``x*_v(0)`` and ended at its pre-impact state ``x*_v(T_v) = x-_v``:

* ``Phi_v(T_v)`` ``(n_x, n_x)``: the trajectory sensitivity, from the variational
  equation ``Phi' = J(x*(t)) Phi``, ``Phi(0) = I`` (eq. 22), ``J = d f_cl / dx`` by CasADi
  AD of the closed loop of eq. (7) (:func:`field_function`: the expressions of
  :func:`synth.control.virtual_constraints.control_expressions` rebuilt in SX; ``f =
  model.dynamics`` with no input for a passive model). The state and ``Phi`` are
  integrated together by CasADi's CVODES (Adams-Moulton, functional iteration,
  ``reltol = abstol = VARIATIONAL_TOL``; :func:`variational_integrator`), the field
  evaluated in CasADi's virtual machine or, with ``compiled=True``, as C compiled at -O1
  (:func:`compiled_field`, cached by content hash; same arithmetic);
* ``Pi_v = I - f(x-) psi / (psi f(x-))`` ``(n_x, n_x)``: the saltation matrix (eq. 20),
  ``psi = ds_v/dx (x-)`` the guard gradient (``model.guard_gradient``) and ``f`` the
  pre-impact closed-loop field of ``v``;
* ``D_v = d Delta_v / dx (x-)`` ``(n_x, n_x)``: AD of ``model.impact_function(v)``
  (it includes the relabelling into the next domain's coordinates, eq. 21).

``T_v`` and ``x*_v(0)`` come from one event-located nominal simulation of the cycle
(:func:`synth.sim.hybrid.simulate`, impacts to 1e-13 s), or, with ``step_times`` (e.g. the
stored ``orbit.step_time`` per domain), from the given times with each domain started at
``Delta`` of the previous integrated end state. For a stored orbit they agree with
the stride symmetry ``x*_L(t) = S_x x*_R(t)`` (:func:`synth.cycle.stride_mirror`),
which is not assumed: both domains are integrated with the controller's own
``curves[d]`` and ``xi[d]``.

Measured (tests/test_poincare.py, bench/poincare.py): max |P_fd - P| / max |P| = 3.7e-9
on fivelink and 2.7e-5 on biped3d with FD step 1e-5, the latter shrinking as eps^2
(2.7e-3 at 1e-4, 2.7e-7 at 1e-6): FD truncation, while ``P`` changes by 1e-11 between
``tol`` 1e-12 and 1e-13.

**Role.** This route integrates the state with ``Phi`` and redoes everything for each
(xi, L): it is the reference. Synthesis uses :mod:`synth.analysis.linearization` (the orbit
tabulated once, ``A11(xi)`` and ``A22(L)`` in milliseconds, tested against this module)
and :mod:`synth.analysis.sensitivity` (eqs. 35-36).

**Section basis.** ``DP`` maps onto the tangent space of the post-impact surface
``Sigma = {s_v1(q) = 0}`` and has the flow direction in its kernel. ``A11`` is the
Jacobian of the section map in the chart of :class:`synth.cycle.Section`
(``Section.at(model, v1, x*)``): coordinates ``z = x`` without ``q[j]``, ``j`` the
dependent coordinate (largest ``|ds/dq_j|``),

    A11 = (DP with row j deleted) @ Section.tangent(x*)      (n_x - 1, n_x - 1),

exactly the reduced Jacobian of :func:`synth.sim.poincare_map.fixed_point`. Its eigenvalues
are the nonzero eigenvalues of ``DP``.

**Output feedback (Theorem 1).** With ``e = x - x_hat`` and the observer
``x_hat' = f + g Gamma(x_hat) + L (y - h(x_hat))``, ``L = L0 / eps``
(:mod:`synth.control.observer`), the augmented Jacobian along the orbit (``e = 0``) is
``J_a = [[J11, J12], [0, J22]]`` (eq. 23) with

    J11 = d/dx (f + g Gamma(x)),      J12 = -g dGamma/dx = J_ol - J11,
    J22 = J_ol - L dh/dx,             J_ol = d/dx (f(x) + g(x) u)|_{u = u*(t)}  (eq. 24),

``u*(t) = Gamma(x*(t), xi)`` frozen (so ``J22`` does not depend on ``xi``). The guard
depends on ``x`` only and ``omega = 0`` on the orbit, so ``Pi_a = diag(Pi, I)`` and the
estimate reset ``x_hat+ = Delta(x_hat-)`` gives ``D_a = diag(D, D)`` (eq. 30). Hence per
domain ``M_a,v = diag(D, D) diag(Pi, I) Phi_a(T_v)`` and ``A = prod M_a,v`` is block upper
triangular, ``A = [[A11, A12], [0, A22]]`` ``(2 n_x, 2 n_x)`` with ``A22 = prod D_v
Phi22_v(T_v)`` (eq. 34 in the post-impact convention). :func:`output_feedback_jacobian`
returns it in full coordinates ``(x, e)`` and in the reduced basis ``(z, e)``
``(2 n_x - 1)``: the error is not confined to the section.

Units: rad, rad/s, s. The Jacobians are dimensionless mixtures of these.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from modelgen.compiler import LARGE_FUNCTION_FLAGS
from synth.analysis.jacobians import AugmentedJacobian, ErrorJacobian, StateJacobian
from synth.control import virtual_constraints
from synth.control.compiled import compiled_function
from synth.control.virtual_constraints import control_expressions
from synth.cycle import Section, domain_cycle
from synth.errors import IntegrationFailed, InvalidInput
from synth.sim.hybrid import simulate
from synth.sim.records import StepRecord

__all__ = [
    "VARIATIONAL_TOL",
    "NOMINAL_TOL",
    "field_function",
    "variational_integrator",
    "compiled_field",
    "nominal_cycle",
    "saltation_matrix",
    "impact_jacobian",
    "state_feedback_jacobian",
    "curve_parameter_jacobians",
    "output_feedback_jacobian",
]

Array = np.ndarray

#: ``reltol = abstol`` of CVODES (Adams) on the variational equations (state and Phi
#: together). Entries of Phi are O(1)-O(10); measured accuracy of Phi ~4e-10 on fivelink
#: (vs DOP853 at 1e-12), far below the ~1e-7 of central finite differences.
VARIATIONAL_TOL = 1e-12
#: ``rtol = atol`` of the nominal, event-located simulation giving T_v and x*_v(0).
NOMINAL_TOL = 1e-12


# ---------------------------------------------------------------------- fields
def field_function(
    model: Any, controller: Any, domain: str, curve_directions: Array | None = None
) -> ca.Function:
    """SX ``F(x) -> (f, J, u, J_ol)`` of ``domain`` with the controller's parameters fixed.

    ``f`` ``(n_x,)``: closed-loop field ``f + g Gamma(x, xi)`` of eq. (7) (the passive
    ``f`` when ``controller`` is ``None``); ``J = df/dx`` ``(n_x, n_x)`` by AD; ``u =
    Gamma(x)`` ``(n_u,)`` (N m); ``J_ol = d/dx (f + g u)`` at frozen ``u = Gamma(x)``.

    The expressions are :func:`synth.control.virtual_constraints.control_expressions` in SX with
    symbolic linear solves (the MX QR solves cannot be expanded): SX evaluates ~5x
    faster in CasADi's virtual machine, which the integrator calls.

    Args:
        model: A ``GeneratedModel``.
        controller: A ``VirtualConstraintController`` (its ``curves[domain]``,
            ``xi[domain]``, gains and ``p``), or ``None`` for the passive model.
        domain: The domain.
        curve_directions: ``G`` ``(n_q K, m_C)``: directions in the coefficients ``C`` of
            ``curves[domain]`` (``PhaseCurve.flat``); adds the output ``f_C = df/dC G``
            ``(n_x, m_C)``, forward AD with ``C`` symbolic, then ``C`` set to the curve's.
    """
    n, m = model.n_q, model.n_u
    F = model.casadi
    x = ca.SX.sym("x", 2 * n)
    q, dq = x[:n], x[n:]
    p = ca.DM(model.default_p if controller is None else controller.p)
    M = F[f"M_{domain}"](q)
    h = F[f"h_{domain}"](q, dq, p)
    u_sym = ca.SX.sym("u", m)
    dyn = ca.vertcat(dq, ca.solve(M, ca.mtimes(ca.DM(model.B), u_sym) - h))
    j_ol = ca.Function("j_ol", [x, u_sym], [ca.jacobian(dyn, x)])
    if controller is None:
        u = ca.SX.zeros(m, 1)
        f = ca.vertcat(dq, ca.solve(M, -h))
    else:
        curve = controller.curves[domain]
        flat = ca.DM(curve.flat())
        C = flat if curve_directions is None else ca.SX.sym("C", flat.numel())
        e = control_expressions(
            model,
            domain,
            curve.coefficients.shape[1],
            x,
            ca.DM(controller.xi[domain]),
            C,
            ca.DM([curve.tau_start, curve.tau_end]),
            ca.DM(controller.gains),
            p,
            symbolic_solve=True,
        )
        f, u = e["dx"], e["u"]
    J = ca.jacobian(f, x)
    outputs, names = [f, J, u, j_ol(x, u)], ["f", "J", "u", "J_ol"]
    if curve_directions is not None:
        if controller is None:
            raise InvalidInput(f"{model.name}: the passive model has no phase curves")
        G = np.asarray(curve_directions, dtype=float)
        if G.ndim != 2 or G.shape[0] != flat.numel():
            raise InvalidInput(
                f"{model.name}: curve directions of domain {domain!r} must have "
                f"{flat.numel()} rows (n_q K), got shape {G.shape}"
            )
        f_C = ca.jtimes(f, C, ca.DM(G))
        outputs = ca.substitute([*outputs, f_C], [C], [ca.SX(flat)])
        names.append("f_C")
    return ca.Function(f"field_{domain}", [x], outputs, ["x"], names)


def _measurement_jacobian(model: Any, measurement: Any, x: ca.SX) -> ca.SX:
    """SX ``dh/dx`` ``(zeta, n_x)`` at ``x``."""
    h = measurement.expression(model, x)
    return ca.jacobian(h, x)


def compiled_field(
    model: Any,
    controller: Any,
    domain: str,
    measurement: Any = None,
    curve_directions: Array | None = None,
) -> ca.Function:
    """``field_function``'s ``x -> (f, J)`` as C, compiled and cached by content hash.

    With a ``measurement`` model, ``x -> (f, J, J_ol, dh/dx)`` for the augmented
    (observer) variational equation; with ``curve_directions``, ``f_C`` last (as in
    :func:`field_function`; the directions enter the cache key).

    The controller's numbers (xi, q*(tau), gains, p) are constants of the C code, so a
    new xi compiles anew (biped3d: ~75 s per domain). It compiles with
    :data:`modelgen.compiler.LARGE_FUNCTION_FLAGS` (-O1): gcc at -O3 takes over 10
    minutes on biped3d's ~130k-operation Jacobian, and -O1 code runs only modestly slower.
    The library is ``poincare_field_<domain>-<digest>.so`` in the package's build folder
    (:func:`modelgen.locations.build_dir`).
    Derivatives of the loaded function are by finite differences (``enable_fd``): CVODES
    builds, but never uses, them with functional iteration.
    """
    parts: list[bytes] = [domain.encode(), b"passive"]
    if controller is not None:
        parts = [
            domain.encode(),
            controller.xi[domain].tobytes(),
            controller.curves[domain].flat().tobytes(),
            np.asarray(controller.gains).tobytes(),
            np.asarray(controller.p).tobytes(),
        ]
    name = f"poincare_field_{domain}" if measurement is None else f"poincare_field_aug_{domain}"
    if measurement is not None:
        parts.append(measurement.key().encode())
    if curve_directions is not None:
        parts.append(np.asarray(curve_directions, dtype=float).tobytes())
    # the field's text follows from these numbers and the code of this module and of the
    # control expressions it evaluates
    key = (
        hashlib.sha256(b"|".join(parts)).hexdigest()
        + Path(virtual_constraints.__file__).read_text()
    )

    def build() -> ca.Function:
        field = field_function(model, controller, domain, curve_directions)
        x = ca.SX.sym("x", model.n_x)
        f, J, _, J_ol, *columns = field(x)
        if measurement is None:
            return ca.Function(name, [x], [f, J, *columns])
        dh = _measurement_jacobian(model, measurement, x)
        return ca.Function(name, [x], [f, J, J_ol, dh, *columns])

    return compiled_function(
        model, name, key, build, Path(__file__), {"enable_fd": True}, LARGE_FUNCTION_FLAGS
    )


def variational_integrator(
    model: Any,
    controller: Any,
    domain: str,
    T: float,
    tol: float = VARIATIONAL_TOL,
    gain: Array | None = None,
    measurement: Any = None,
    field: ca.Function | None = None,
    compiled: bool = False,
    curve_directions: Array | None = None,
) -> ca.Function:
    """CVODES integrator of ``x' = f(x)``, ``Phi' = J_a(x) Phi`` over ``[0, T]`` s.

    State ``y = (x, vec Phi)`` (column-major). Without ``gain``, ``Phi`` is ``(n_x,
    n_x)`` and ``J_a = J``; with the observer gain ``L = gain`` ``(n_x, zeta)`` and its
    ``measurement``, ``Phi`` is the ``(2 n_x, 2 n_x)`` sensitivity of ``(x, e)`` with
    ``J_a = [[J, J_ol - J], [0, J_ol - L dh/dx]]`` (module docstring, eqs. 23-24).

    Method: CVODES Adams-Moulton (order up to 12) with functional iteration at
    ``reltol = abstol = tol``: on the fivelink stride it matches DOP853 at 1e-12 to
    4e-10 with ~7k field evaluations (DOP853 needs ~20k, BDF ~3k but loses digits).
    ``field`` is :func:`field_function` (or with ``compiled``, :func:`compiled_field`)
    of the domain if already built. With
    ``compiled``, ``f`` and ``J`` (and ``J_ol``, ``dh/dx``) come from :func:`compiled_field`
    and the ODE is an MX graph around it (same arithmetic, ~5-10x faster evaluation).

    With ``curve_directions`` ``G`` ``(n_q K, m_C)`` (state feedback only), the state
    also holds the parameter columns ``vec Phi_C`` ``(n_x, m_C)``, ``Phi_C' = J Phi_C +
    f_C``, ``f_C = df/dC G`` (:func:`field_function`); started at zero they are the
    sensitivity ``dx(T)/dC G`` at the fixed time ``T``. ``field`` must then have been
    built with the same directions.
    """
    n = model.n_x
    if curve_directions is not None and gain is not None:
        raise InvalidInput(f"{model.name}: curve parameter columns are for state feedback only")
    m_C = 0 if curve_directions is None else int(np.shape(curve_directions)[1])
    if compiled:
        xm = ca.MX.sym("x", n)
        fn = field or compiled_field(model, controller, domain, measurement, curve_directions)
        outs = fn(xm)
        fe, Je = outs[0], outs[1]
        if gain is not None:
            Je = ca.blockcat(
                [
                    [Je, outs[2] - Je],
                    [ca.MX(n, n), outs[2] - ca.mtimes(ca.DM(gain), outs[3])],
                ]
            )
        k = Je.shape[0]
        Pm = ca.MX.sym("Phi", k, k)
        Cm = ca.MX.sym("Phi_C", n, m_C)
        ode_m = [fe, ca.vec(ca.mtimes(Je, Pm))]
        if m_C:
            ode_m.append(ca.vec(ca.mtimes(Je, Cm) + outs[-1]))
        return ca.integrator(
            f"variational_{domain}",
            "cvodes",
            {"x": ca.vertcat(xm, ca.vec(Pm), ca.vec(Cm)), "ode": ca.vertcat(*ode_m)},
            0.0,
            float(T),
            _cvodes_options(tol),
        )
    if field is None:
        field = field_function(model, controller, domain, curve_directions)
    x = ca.SX.sym("x", n)
    f, J, _, J_ol, *columns = field(x)
    if gain is None:
        Ja = J
    else:
        Ja = ca.blockcat(
            [
                [J, J_ol - J],
                [
                    ca.SX.zeros(n, n),
                    J_ol - ca.mtimes(ca.DM(gain), _measurement_jacobian(model, measurement, x)),
                ],
            ]
        )
    k = Ja.shape[0]
    Phi = ca.SX.sym("Phi", k, k)
    Phi_C = ca.SX.sym("Phi_C", n, m_C)
    parts = [f, ca.vec(ca.mtimes(Ja, Phi))]
    if m_C:
        parts.append(ca.vec(ca.mtimes(J, Phi_C) + columns[0]))
    ode = ca.vertcat(*parts)
    opts = _cvodes_options(tol)
    return ca.integrator(
        f"variational_{domain}",
        "cvodes",
        {"x": ca.vertcat(x, ca.vec(Phi), ca.vec(Phi_C)), "ode": ode},
        0.0,
        float(T),
        opts,
    )


def _cvodes_options(tol: float) -> dict[str, Any]:
    """CVODES Adams-Moulton with functional iteration at ``reltol = abstol = tol``."""
    return {
        "abstol": tol,
        "reltol": tol,
        "linear_multistep_method": "adams",
        "nonlinear_solver_iteration": "functional",
        "max_num_steps": 1000000,
    }


def saltation_matrix(f_minus: Array, psi: Array) -> Array:
    """``Pi = I - f psi / (psi f)`` (eq. 20), ``(n_x, n_x)``.

    Args:
        f_minus: Pre-impact closed-loop field ``f(x-)`` ``(n_x,)``.
        psi: Guard gradient ``ds/dx (x-)`` ``(n_x,)``.
    """
    f_minus, psi = np.asarray(f_minus, dtype=float), np.asarray(psi, dtype=float)
    return np.eye(f_minus.size) - np.outer(f_minus, psi) / float(psi @ f_minus)


def impact_jacobian(model: Any, domain: str, x_minus: Array) -> Array:
    """``D = d Delta / dx (x-)`` ``(n_x, n_x)`` by AD of ``model.impact_function``."""
    delta = model.impact_function(domain)
    x = ca.MX.sym("x", model.n_x)
    jac = ca.Function("dDelta", [x], [ca.jacobian(delta(x)[0], x)])
    return np.asarray(jac(np.asarray(x_minus, dtype=float)).full())


def nominal_cycle(
    model: Any, controller: Any, domain: str, x0: Array, tol: float = NOMINAL_TOL
) -> tuple[StepRecord, ...]:
    """Step records of one cycle from the post-impact state ``x0`` (event-located).

    Args:
        model: A ``GeneratedModel``.
        controller: The controller, or ``None`` (passive).
        domain: First domain of the cycle.
        x0: Post-impact state of ``domain`` ``(n_x,)``.
        tol: ``rtol = atol`` of DOP853.
    """
    steps = len(domain_cycle(model, domain))
    x0 = np.asarray(x0, dtype=float)
    return simulate(model, controller, domain, x0, steps=steps, rtol=tol, atol=tol).steps


# ---------------------------------------------------------------------- API
def _jacobians(
    model: Any,
    controller: Any,
    domain: str,
    x0: Array,
    tol: float,
    observer: Any = None,
    compiled: bool = False,
    step_times: Any = None,
    curve_directions: Any = None,
) -> tuple[StateJacobian, Array | None, tuple[Array, ...], tuple[Array, ...]]:
    """The cycle's Jacobians, each step's post-impact start and parameter factors.

    The parameter factors are ``D_v Pi_v Phi_C,v(T_v)`` (none without ``curve_directions``).
    """
    x0 = np.asarray(x0, dtype=float)
    n = model.n_x
    cycle = domain_cycle(model, domain)
    if step_times is None:
        records: list[Any] = list(nominal_cycle(model, controller, domain, x0))
    else:
        if len(step_times) != len(cycle):
            raise InvalidInput(f"{model.name}: need {len(cycle)} step times for {cycle}")
        records = [None] * len(cycle)
    P = np.eye(n)
    Aa = np.eye(2 * n) if observer is not None else None
    factors, times, end_error = [], [], 0.0
    starts: list[Array] = []
    curve_factors: list[Array] = []
    x_start = x0
    for k_step, (d, rec) in enumerate(zip(cycle, records, strict=True)):
        if rec is not None:
            T = rec.t_impact - rec.t_start
            x_start = rec.x_start
        else:
            T = float(step_times[k_step])
        L = observer.gains.L(d) if observer is not None else None
        meas = observer.measurement if observer is not None else None
        G = None if curve_directions is None else np.asarray(curve_directions[d], dtype=float)
        field = (
            compiled_field(model, controller, d, meas, G)
            if compiled
            else field_function(model, controller, d, G)
        )
        integrator = variational_integrator(
            model, controller, d, T, tol, L, meas, field, compiled, G
        )
        k = n if L is None else 2 * n
        m_C = 0 if G is None else G.shape[1]
        y0 = np.concatenate([x_start, np.eye(k).ravel(order="F"), np.zeros(n * m_C)])
        starts.append(x_start)
        try:
            y = np.asarray(integrator(x0=y0)["xf"]).ravel()
        except RuntimeError as exc:
            raise IntegrationFailed(model.name, d, T, f"variational equation: {exc}") from None
        x_end, Phi = y[:n], y[n : n + k * k].reshape(k, k, order="F")
        if rec is not None:
            x_minus = rec.x_minus
            end_error = max(end_error, float(np.max(np.abs(x_end - x_minus))))
        else:  # no event location: the integrated end state, checked on the guard
            x_minus = x_end
            end_error = max(end_error, abs(model.guard(d, x_end)[0]))
            x_start = model.impact(d, x_end)[0]
        f_minus = np.asarray(field(x_minus)[0]).ravel()
        Pi = saltation_matrix(f_minus, model.guard_gradient(d, x_minus))
        D = impact_jacobian(model, d, x_minus)
        Phi11 = Phi[:n, :n]
        P = D @ Pi @ Phi11 @ P
        if Aa is not None:
            Da = np.zeros((2 * n, 2 * n))
            Da[:n, :n] = D
            Da[n:, n:] = D
            Pia = np.eye(2 * n)
            Pia[:n, :n] = Pi
            Aa = Da @ Pia @ Phi @ Aa
        factors.append(D @ Pi @ Phi11)
        if G is not None:
            curve_factors.append(D @ Pi @ y[n + k * k :].reshape(n, m_C, order="F"))
        times.append(T)
    sec = Section.at(model, domain, x0)
    A11 = np.delete(P, sec.dependent, axis=0) @ sec.tangent(x0)
    result = StateJacobian(
        P=P,
        A11=A11,
        section=sec,
        x0=x0,
        domains=tuple(cycle),
        step_times=tuple(times),
        factors=tuple(factors),
        end_error=end_error,
    )
    return result, Aa, tuple(starts), tuple(curve_factors)


def state_feedback_jacobian(
    model: Any,
    controller: Any,
    domain: str,
    x0: Array,
    tol: float = VARIATIONAL_TOL,
    compiled: bool = False,
    step_times: Any = None,
) -> StateJacobian:
    """Jacobian of the closed-loop Poincare map at its fixed point ``x0`` (eqs. 18-21, 32).

    Args:
        model: A ``GeneratedModel``.
        controller: ``VirtualConstraintController`` (e.g. ``load_orbit(model).controller``)
            or ``None`` for the passive model (``f = model.dynamics``, no input).
        domain: First domain of the cycle.
        x0: Post-impact fixed point of ``domain`` ``(n_x,)`` (rad, rad/s).
        tol: ``reltol = abstol`` of the variational integration (CVODES Adams).
        compiled: Evaluate the field and its Jacobian as compiled C
            (:func:`compiled_field`; compiles on first use, cached).
        step_times: ``T_v`` (s) of each domain of the cycle, e.g. ``(orbit.step_time,)
            * 2``: skips the event-located nominal simulation; each domain then starts
            at ``Delta`` of the previous integrated end state. Default: simulate.

    Returns:
        The :class:`~synth.analysis.jacobians.StateJacobian` (its ``end_error`` set).
    """
    return _jacobians(model, controller, domain, x0, tol, compiled=compiled, step_times=step_times)[
        0
    ]


def curve_parameter_jacobians(
    model: Any,
    controller: Any,
    domain: str,
    x0: Array,
    curve_directions: Any,
    tol: float = VARIATIONAL_TOL,
    compiled: bool = False,
    step_times: Any = None,
) -> tuple[StateJacobian, tuple[Array, ...], tuple[Array, ...]]:
    """Per-step Jacobians of the post-impact states in the state and in the phase curves.

    A change ``dC_v = G_v dbeta_v`` of domain ``v``'s curve coefficients during its step
    moves the step's post-impact state by ``D_v Pi_v Phi_C,v(T_v) dbeta_v``: the
    parameter columns ``Phi_C`` of the variational equation (``Phi_C' = J Phi_C + df/dC
    G_v``, ``Phi_C(0) = 0``, :func:`variational_integrator`) at the nominal ``T_v``, then
    the same saltation (the guard depends on ``x`` only, so a change of the impact time
    enters as for a state perturbation) and impact Jacobian as ``M_v``.

    Args:
        model: A ``GeneratedModel``.
        controller: The ``VirtualConstraintController`` (its curves are the nominal ones).
        domain: First domain of the cycle.
        x0: Post-impact fixed point of ``domain`` ``(n_x,)`` (rad, rad/s).
        curve_directions: ``G_v`` ``(n_q K_v, m_v)`` of each domain of the cycle.
        tol: ``reltol = abstol`` of the variational integration (CVODES Adams).
        compiled: As in :func:`state_feedback_jacobian` (a library per set of directions).
        step_times: As in :func:`state_feedback_jacobian`.

    Returns:
        ``(state, curve_factors, starts)``: the :class:`StateJacobian` (``factors`` are
        ``M_v``), ``D_v Pi_v Phi_C,v(T_v)`` ``(n_x, m_v)`` and the post-impact start
        ``x*_v`` ``(n_x,)`` of each step of the cycle, in order.
    """
    missing = [d for d in domain_cycle(model, domain) if d not in curve_directions]
    if controller is None or missing:
        raise InvalidInput(
            f"{model.name}: curve parameter Jacobians need a controller and curve "
            f"directions for every domain (missing {missing})"
        )
    state, _, starts, curve_factors = _jacobians(
        model, controller, domain, x0, tol, None, compiled, step_times, curve_directions
    )
    return state, curve_factors, starts


def output_feedback_jacobian(
    model: Any,
    observer: Any,
    domain: str,
    x0: Array,
    tol: float = VARIATIONAL_TOL,
    compiled: bool = False,
    step_times: Any = None,
) -> AugmentedJacobian:
    """Theorem 1's ``A = [[A11, A12], [0, A22]]`` of the observer-based output feedback.

    Args:
        model: A ``GeneratedModel``.
        observer: A ``synth.control.observer.Observer`` (its controller, measurement and
            gains).
        domain: First domain of the cycle.
        x0: Post-impact fixed point of ``domain`` ``(n_x,)``; the error is zero on it.
        tol: ``reltol = abstol`` of the variational integration (CVODES Adams).
        compiled: As in :func:`state_feedback_jacobian` (a separate library with the
            measurement Jacobian).
        step_times: As in :func:`state_feedback_jacobian`.

    Returns:
        The :class:`~synth.analysis.jacobians.AugmentedJacobian` (full and reduced).
    """
    state, Aa, *_ = _jacobians(
        model, observer.controller, domain, x0, tol, observer, compiled, step_times
    )
    assert Aa is not None
    n = model.n_x
    A12 = Aa[:n, n:]
    A22 = Aa[n:, n:]
    j = state.section.dependent
    A_red = np.block([[state.A11, np.delete(A12, j, axis=0)], [np.zeros((n, n - 1)), A22]])
    return AugmentedJacobian(
        A=Aa, A_reduced=A_red, A12=A12, state=state, error=ErrorJacobian(A22, ())
    )
