"""The closed loops as the compiled hybrid stepper sees them: field, guard, probe of ``(z, P)``.

:mod:`synth.sim.stepper` integrates a continuous phase in C. It needs, per domain, these
CasADi functions of the state ``z`` and one packed parameter vector ``P`` (so one C
pointer carries every controller and observer parameter):

- ``field(z, P, series) -> dz``: the closed loop (:func:`closed_loop_function`,
  ``z = x``) or the observer loop (:func:`augmented_function`, ``z = (x, x_hat)``): the
  same formulas as the compiled functions the scipy route integrates, generated as SX
  with symbolic solves (the mass matrix by LDLᵀ, :mod:`synth.control.linear_solves`)
  instead of MX with run-time QR, and with CasADi's common-subexpression elimination
  across the model terms it inlines (one flat C function, faster; the two agree to
  round-off, tests/test_stepper.py);
- ``phase(z) -> tau``: the phase (rad) the feedback's outputs are evaluated at (of ``x``,
  or of ``x_hat`` for the observer). The stepper's C code evaluates the outputs' phase
  curve there, ``series = (H q*, H q*', H q*'')`` ``(3 n_u,)`` (:class:`PhaseSeries`),
  and hands it to ``field`` and ``probe``: in C the series is one vectorized loop over
  the terms instead of straight-line SX inside the field;
- ``guard(z) -> (s, sigma)``: swing-foot height and rate of the plant part (m, m/s);
- ``probe(z, P, series) -> (dz, row)``: the field again and the probe row ``(s, sigma,
  F_n, |F_t|, u, vec D)``: guard, stance-foot normal and tangential force (N, from the
  plant's closed-loop accelerations and the pushes), the torques the plant receives
  (``(n_u,)`` N m) and the decoupling matrix ``D = L_g L_f z`` (``(n_u, n_u)``
  column-major) at the state the feedback is evaluated at (``x``, or ``x_hat`` for the
  observer); the unforced model's row ends after ``|F_t|``. The stepper evaluates it
  in place of the field at every step's end (DOP853's last stage is the field there), so
  the contact checks at the mesh cost only the row's instructions that the field does
  not already compute. ``dz`` is the same expression as ``field``'s, so the same number
  to the bit.

:class:`LoopDefinition` carries them with ``P`` and a cache key. The unforced model has no
phase curve: its functions take ``(z, P)``.

``P`` as the stepper passes it is the series block (:func:`series_block`, empty without a
curve) followed by the CasADi functions' own ``P``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.feedback import Controller
from synth.control.linear_solves import ldl_solve
from synth.control.observer import MeasurementModel, Observer, augmented_function
from synth.control.virtual_constraints import (
    PHASE_MARGIN,
    PhaseCurve,
    VirtualConstraintController,
    closed_loop_function,
)
from synth.sim.disturbance import point_jacobian

__all__ = [
    "PROBE_FIELDS",
    "SERIES_HEADER",
    "SERIES_LANES",
    "LoopFunctions",
    "PhaseSeries",
    "LoopDefinition",
    "passive_loop",
    "plant_loop",
    "observer_loop",
    "loop_definition",
    "loop_domains",
    "output_form",
    "series_block",
]

#: The scalar outputs of ``probe`` before the decoupling matrix.
PROBE_FIELDS = ("s", "sigma", "normal_force", "tangential_force")
#: Entries of the series block before its coefficients: the phase range (tau_start,
#: tau_end) and the ends of the range widened by ``PHASE_MARGIN`` (lo, hi), rad.
SERIES_HEADER = 4
#: Doubles in one of the series' C vectors: each of q*, q*', q*'' has its rows padded to
#: a multiple of this.
SERIES_LANES = 4


@dataclass(frozen=True)
class PhaseSeries:
    """Shape of the outputs' phase curve the stepper's C code evaluates (``series_block``).

    Attributes:
        rows: Outputs (``n_u``).
        length: Terms of the Chebyshev series (K).
    """

    rows: int
    length: int

    @property
    def padded_rows(self) -> int:
        """Rows rounded up to a multiple of ``SERIES_LANES``."""
        return -(-self.rows // SERIES_LANES) * SERIES_LANES

    @property
    def padded_length(self) -> int:
        """Terms rounded up to a multiple of 8.

        The C code sums the terms in pairs and builds the basis T_k four at a time from
        T_0 .. T_7.
        """
        return max(8, -(-self.length // 8) * 8)

    @property
    def size(self) -> int:
        """Doubles in the block."""
        return SERIES_HEADER + self.padded_length * 3 * self.padded_rows


def series_block(curve: PhaseCurve, shape: PhaseSeries) -> np.ndarray:
    """The outputs' curve ``curve`` (``(n_u, K)`` coefficients: H q*) packed for the C series.

    Layout: :data:`SERIES_HEADER` entries, then for each term k (``shape.padded_length``,
    zero past K) the coefficients of q*, dq*/dtau and d2q*/dtau2 (``PhaseCurve.series``),
    each over ``shape.padded_rows`` rows (zero past n_u). The C code evaluates
    :func:`synth.control.virtual_constraints.chebyshev_series_function`'s curve from it:
    the series on the widened range, its tangent beyond.
    """
    lo, hi = sorted((curve.tau_start, curve.tau_end))
    margin = PHASE_MARGIN * (hi - lo)
    header = [curve.tau_start, curve.tau_end, lo - margin, hi + margin]
    m, K = curve.coefficients.shape
    terms = np.zeros((shape.padded_length, 3, shape.padded_rows))
    for j, c in enumerate(curve.series()):
        terms[:K, j, :m] = c.T
    return np.concatenate([header, terms.ravel()])


class LoopFunctions(NamedTuple):
    """The CasADi functions of one loop (see the module).

    ``phase`` is ``None`` without a phase curve, and then ``field`` and ``probe`` take no
    ``series``.
    """

    field: ca.Function
    guard: ca.Function
    probe: ca.Function
    phase: ca.Function | None


@dataclass(frozen=True, eq=False)
class LoopDefinition:
    """A closed loop of one domain, packed for the compiled stepper.

    Attributes:
        name: C identifier of the loop's library (``plant_loop_R``, ``observer_loop_R``).
        key: Everything the generated functions depend on besides the model (domain,
            series length, measurements); the cache key of the library.
        n_state: Size of ``z``: ``n_x`` (plant) or ``2 n_x`` (plant + estimate).
        parameters: The packed ``P`` ``(n_P,)`` of this controller (and observer): the
            series block, then the CasADi functions' ``P``.
        build: Returns the loop's :class:`LoopFunctions`.
        singular_error: ``(z, rcond) -> DecouplingSingular``: the feedback's own error
            for a singular decoupling matrix found by the probe at ``z``.
        n_torque: Torques in the probe after :data:`PROBE_FIELDS` (``n_u``; 0 for the
            unforced model).
        push_points: Points (or ``"com"``) that external forces may push: the C
            functions then take ``P`` followed by the forces ``(3 k,)`` N in world axes,
            which add ``M^-1 sum_i J_i^T F_i`` to the plant's accelerations (as
            :func:`synth.sim.disturbance.push_acceleration`) and whose total the probe
            takes out of the ground reaction.
        series: Shape of the outputs' phase curve (``None``: the unforced model).
    """

    name: str
    key: str
    n_state: int
    parameters: np.ndarray
    build: Callable[[], LoopFunctions]
    singular_error: Callable[[np.ndarray, float], Exception]
    n_torque: int
    push_points: tuple[str, ...] = ()
    series: PhaseSeries | None = None


def _push_suffix(points: tuple[str, ...]) -> str:
    """Library-name suffix of the pushed variant (point names may hold any character)."""
    if not points:
        return ""
    return "_push_" + "_".join("".join(c if c.isalnum() else "_" for c in p) for p in points)


def output_form(
    model: GeneratedModel, arguments: list[np.ndarray]
) -> tuple[PhaseSeries, np.ndarray, list[np.ndarray]]:
    """Controller arguments ``xi, C, range, gains, p`` -> series shape, block, ``[xi, gains, p]``.

    The stepper evaluates the outputs' curve H q*(tau) (n_u rows, not n_q) in C from the
    block (:func:`series_block`); its CasADi functions take the rest.
    """
    xi, C, rng, gains, p = arguments
    n, m = model.n_q, model.n_u
    H = np.reshape(xi, (m, n), order="F")
    curve = PhaseCurve(float(rng[0]), float(rng[1]), H @ np.reshape(C, (n, -1), order="F"))
    shape = PhaseSeries(m, curve.coefficients.shape[1])
    return shape, series_block(curve, shape), [xi, gains, p]


def _split(P: ca.SX, sizes: list[int]) -> list[ca.SX]:
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist()
    return list(ca.vertsplit(P, offsets))


def _probe_outputs(
    model: GeneratedModel,
    domain: str,
    x: ca.SX,
    ddq: ca.SX,
    u: ca.SX,
    decoupling: ca.SX,
    p: ca.SX,
    push_force: ca.SX | None = None,
) -> ca.SX:
    """Probe outputs at plant state ``x``, accelerations ``ddq`` (pushes in) and torques ``u``.

    The ground reaction is Newton's law for the whole robot, ``m a_com - m g``, less
    the total push force ``push_force`` ``(3,)`` N when one acts.
    """
    n = model.n_q
    F = model.casadi
    s, sigma = F[f"guard_{domain}"](x[:n], x[n:])
    grf = F[f"grf_{domain}"](x[:n], x[n:], ddq, p)
    if push_force is not None:
        grf = grf - push_force
    tangential = ca.sqrt(grf[0] ** 2 + grf[1] ** 2)
    return ca.vertcat(s, sigma, grf[2], tangential, u, ca.vec(decoupling))  # vec: column-major


def _functions(
    model: GeneratedModel,
    domain: str,
    z: ca.SX,
    P: ca.SX,
    dz: ca.SX,
    probe_ddq: ca.SX,
    u: ca.SX,
    decoupling: ca.SX,
    p: ca.SX,
    points: tuple[str, ...],
    series: ca.SX | None = None,
    feedback_state: ca.SX | None = None,
) -> LoopFunctions:
    """The loop's functions from its expressions in the symbols ``z``, ``P`` (and ``series``).

    ``probe_ddq`` is the plant's acceleration the probe's contact forces use, ``u`` the
    plant's torques (empty for the unforced model). With push
    ``points`` the functions take ``(P, forces)``: the field adds the pushes'
    accelerations to the plant part of ``dz``, and the probe adds them to
    ``probe_ddq`` and takes the pushes out of the ground reaction. With ``series`` (the
    outputs' curve the expressions use) field and probe take it as their last input, and
    ``phase`` is the phase of ``feedback_state`` (the part of ``z`` the feedback reads).
    """
    n = model.n_q
    forces = ca.SX.sym("forces", 3 * len(points))
    push_force = None
    if points:
        q = z[:n]
        tau = ca.SX.zeros(n)
        push_force = ca.SX.zeros(3)
        for i, point in enumerate(points):
            J = point_jacobian(model, domain, point)(q)
            tau += ca.mtimes(J.T, forces[3 * i : 3 * i + 3])
            push_force += forces[3 * i : 3 * i + 3]
        push = ldl_solve(model.casadi[f"M_{domain}"](q), tau)
        dz = ca.vertcat(dz[:n], dz[n : 2 * n] + push, dz[2 * n :])
        probe_ddq = probe_ddq + push
    probe = _probe_outputs(model, domain, z[: model.n_x], probe_ddq, u, decoupling, p, push_force)
    inputs, names = [z, ca.vertcat(P, forces)], ["z", "P"]
    phase = None
    if series is not None:
        assert feedback_state is not None
        inputs, names = [*inputs, series], [*names, "series"]
        tau = model.casadi[f"phase_terms_{domain}"](feedback_state[:n], feedback_state[n:])[0]
        phase = ca.Function("hz_loop_phase", [z], [tau], ["z"], ["tau"], {"cse": True})
    s, sigma = model.casadi[f"guard_{domain}"](z[:n], z[n : 2 * n])
    # cse: M, h, the phase terms and the IMU angles each inline their own kinematics of
    # the same q; merging the equal subexpressions shortens the field
    cse = {"cse": True}
    return LoopFunctions(
        ca.Function("hz_loop_field", inputs, [dz], names, ["dz"], cse),
        ca.Function("hz_loop_guard", [z], [ca.vertcat(s, sigma)], ["z"], ["s_sigma"], cse),
        ca.Function("hz_loop_probe", inputs, [dz, probe], names, ["dz", "probe"], cse),
        phase,
    )


def passive_loop(
    model: GeneratedModel, domain: str, p: np.ndarray, push_points: tuple[str, ...] = ()
) -> LoopDefinition:
    """The unforced model ``x' = f(x)`` of ``domain`` (``P = p``, the model parameters).

    Its probe has no decoupling matrix (``n_probe = 4``).
    """

    def build() -> LoopFunctions:
        n = model.n_q
        z = ca.SX.sym("z", model.n_x)
        P = ca.SX.sym("P", np.size(p))
        F = model.casadi
        ddq = ldl_solve(F[f"M_{domain}"](z[:n]), -F[f"h_{domain}"](z[:n], z[n:], P))
        dz = ca.vertcat(z[n:], ddq)
        empty = ca.SX(0, 1)
        return _functions(model, domain, z, P, dz, ddq, empty, empty, P, push_points)

    def never(z: np.ndarray, rcond: float) -> Exception:
        raise AssertionError("the unforced model has no decoupling matrix")

    return LoopDefinition(
        name=f"passive_loop_{domain}" + _push_suffix(push_points),
        key=f"{domain}:{np.size(p)}:{push_points}",
        n_state=model.n_x,
        parameters=np.atleast_1d(np.asarray(p, dtype=float)),
        build=build,
        singular_error=never,
        n_torque=0,
        push_points=push_points,
    )


def plant_loop(
    model: GeneratedModel,
    domain: str,
    series: PhaseSeries,
    block: np.ndarray,
    parameters: list[np.ndarray],
    singular_error: Callable[[np.ndarray, float], Exception],
    push_points: tuple[str, ...] = (),
) -> LoopDefinition:
    """The closed loop ``x' = f(x) + g(x) Gamma(x)`` of ``domain`` for the stepper.

    Args:
        model: The generated model.
        domain: The domain.
        series: Shape of the outputs' phase curve.
        block: Its series block.
        parameters: xi, gains, p (:func:`output_form` of
            ``controller.parameter_arguments(domain)``, as the block).
        singular_error: See :class:`LoopDefinition`.
        push_points: See :class:`LoopDefinition`.
    """
    sizes = [int(np.size(a)) for a in parameters]

    def build() -> LoopFunctions:
        loop = closed_loop_function(
            model, domain, series.length, symbolic_solve=True, series_values=True
        )
        z = ca.SX.sym("z", model.n_x)
        P = ca.SX.sym("P", sum(sizes))
        S = ca.SX.sym("series", 3 * series.rows)
        xi, gains, p = _split(P, sizes)
        dx, u, _z, _dz, decoupling = loop(z, xi, S, gains, p)
        ddq = dx[model.n_q :]
        return _functions(model, domain, z, P, dx, ddq, u, decoupling, p, push_points, S, z)

    return LoopDefinition(
        name=f"plant_loop_{domain}" + _push_suffix(push_points),
        key=f"{domain}:{series}:{sizes}:{push_points}",
        n_state=model.n_x,
        parameters=np.concatenate([block, *(np.ravel(a) for a in parameters)]),
        build=build,
        singular_error=singular_error,
        n_torque=model.n_u,
        push_points=push_points,
        series=series,
    )


def observer_loop(
    model: GeneratedModel,
    domain: str,
    series: PhaseSeries,
    block: np.ndarray,
    measurement: MeasurementModel,
    parameters: list[np.ndarray],
    singular_error: Callable[[np.ndarray, float], Exception],
    push_points: tuple[str, ...] = (),
) -> LoopDefinition:
    """The plant driven by ``Gamma(x_hat)`` plus the observer of eq. (5), ``z = (x, x_hat)``.

    Args:
        model: The generated model.
        domain: The domain.
        series: Shape of the outputs' phase curve (evaluated at x_hat's phase).
        block: Its series block.
        measurement: What the observer measures.
        parameters: xi, gains, p (:func:`output_form` of
            ``controller.parameter_arguments``), then vec L0 (column-major) and ``(eps,)``.
        singular_error: See :class:`LoopDefinition`.
        push_points: See :class:`LoopDefinition`.
    """
    sizes = [int(np.size(a)) for a in parameters]
    n_x = model.n_x

    def build() -> LoopFunctions:
        stepper_form = {"symbolic_solve": True, "series_values": True}
        augmented = augmented_function(model, domain, series.length, measurement, **stepper_form)
        loop = closed_loop_function(model, domain, series.length, **stepper_form)
        z = ca.SX.sym("z", 2 * n_x)
        P = ca.SX.sym("P", sum(sizes))
        S = ca.SX.sym("series", 3 * series.rows)
        xi, gains, p, L0, eps = _split(P, sizes)
        dx, dx_hat, _u, _y = augmented(z[:n_x], z[n_x:], xi, S, gains, p, L0, eps)
        # The probe needs only the plant's acceleration under Gamma(x_hat), not the
        # estimate's dynamics: the feedback at the estimate, then one plant solve.
        _dx, u, _z, _dz, decoupling = loop(z[n_x:], xi, S, gains, p)
        n = model.n_q
        F = model.casadi
        rhs = ca.mtimes(ca.DM(model.B), u) - F[f"h_{domain}"](z[:n], z[n:n_x], p)
        ddq = ldl_solve(F[f"M_{domain}"](z[:n]), rhs)
        dz = ca.vertcat(dx, dx_hat)
        return _functions(model, domain, z, P, dz, ddq, u, decoupling, p, push_points, S, z[n_x:])

    return LoopDefinition(
        name=f"observer_loop_{domain}" + _push_suffix(push_points),
        key=f"{domain}:{series}:{measurement.key()}:{sizes}:{push_points}",
        n_state=2 * n_x,
        parameters=np.concatenate([block, *(np.ravel(a) for a in parameters)]),
        build=build,
        singular_error=singular_error,
        n_torque=model.n_u,
        push_points=push_points,
        series=series,
    )


def loop_definition(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    p: np.ndarray | None = None,
    push_points: tuple[str, ...] = (),
) -> LoopDefinition | None:
    """The loop of ``controller`` in ``domain`` for the compiled stepper.

    ``controller`` is a ``VirtualConstraintController``, an ``Observer``, or ``None`` for
    the unforced model with parameters ``p`` (default the model's); ``push_points`` as
    in :class:`LoopDefinition`. Returns ``None`` for any other controller (the stepper
    then cannot run it; the scipy route can).
    """
    if controller is None:
        p_ = model.default_p if p is None else np.atleast_1d(p)
        return passive_loop(model, domain, p_, push_points)
    if isinstance(controller, Observer):
        observer = controller
        ctl = observer.controller
        gains = observer.gains
        series, block, parameters = output_form(ctl.model, ctl.parameter_arguments(domain))
        parameters += [gains.L0[domain].ravel(order="F"), np.array([gains.eps[domain]])]
        n_x = observer.model.n_x

        def at_estimate(z: np.ndarray, rcond: float) -> Exception:
            return ctl.singular_decoupling(domain, z[n_x:], rcond)

        return observer_loop(
            observer.model,
            domain,
            series,
            block,
            observer.measurement,
            parameters,
            at_estimate,
            push_points,
        )
    if isinstance(controller, VirtualConstraintController):
        state_feedback = controller

        def at_state(z: np.ndarray, rcond: float) -> Exception:
            return state_feedback.singular_decoupling(domain, z, rcond)

        series, block, parameters = output_form(
            controller.model, controller.parameter_arguments(domain)
        )
        return plant_loop(
            controller.model, domain, series, block, parameters, at_state, push_points
        )
    return None


def loop_domains(model: GeneratedModel, controller: Controller | None) -> tuple[str, ...]:
    """The domains :func:`loop_definition` defines a loop of ``controller`` in."""
    if controller is None:
        return model.domains
    if isinstance(controller, Observer):
        return tuple(controller.controller.curves)
    if isinstance(controller, VirtualConstraintController):
        return tuple(controller.curves)
    return ()
