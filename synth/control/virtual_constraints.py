"""Virtual-constraint controllers (paper Example 1, eqs. 6-8 and 47), compiled.

Controlled outputs of domain v (eq. 47)::

    z = H(xi) (q - q*(tau)),    xi = vec(H) (column-major), H in R^{m x n}

with tau(q) the phasing variable and q*(tau) the gait's configuration as a function of
phase (a Chebyshev series whose coefficients are inputs, so one compiled function serves
every gait of a model). With e = q - q*(tau), tau_dot = dtau/dq dq and ``bias`` the part
of tau_ddot not depending on ddq,

    dz  = H (dq - q*' tau_dot)                              (= L_f z)
    ddz = A ddq + b,   A = H (I - q*' dtau/dq),  b = -H (q*'' tau_dot^2 + q*' bias)

and with ddq = M^-1 (B u - h) (linear solves, never an inverse):

    L_g L_f z = A M^-1 B,    L_f^2 z = b - A M^-1 h,
    u = (L_g L_f z)^-1 (-L_f^2 z - k1 dz - k0 z)             (eq. 7)

The whole closed-loop vector field is one CasADi MX function (QR linear solves),
generated as C, compiled and cached by content hash; derivatives with respect to x and
xi come from CasADi's AD of the same graph. The symbolic model terms (M, h, tau, dtau/dq,
bias) are modelgen's SymPy derivation; the composition lives here because it depends on
the chosen output family, not on the robot.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np
from numpy.polynomial import chebyshev
from scipy.linalg import lapack
from scipy.optimize import brentq

from modelgen.runtime import FastCall, GeneratedModel
from synth.control.compiled import compiled_function
from synth.control.linear_solves import general_solve, mass_solve
from synth.errors import InvalidInput, SynthError

__all__ = [
    "DecouplingSingular",
    "PhaseCurve",
    "VirtualConstraintController",
    "output_gains",
    "mirror_output_matrix",
    "SETTLING_TIME",
    "PHASE_MARGIN",
    "closed_loop_function",
    "compiled_closed_loop",
    "chebyshev_derivative_matrix",
    "chebyshev_series_function",
    "control_expressions",
    "controller_symbols",
]

#: Settling time of the output dynamics ddz + k1 dz + k0 z = 0 (paper sec. 6.3), s.
SETTLING_TIME = 0.02
#: The phase curves' series is used this far (fraction of the phase range) past both ends
#: before its tangent takes over: it covers the perturbations of finite
#: differences and Newton steps around the orbit (1e-5 rad against ranges of ~0.3 rad),
#: and a degree-60 Chebyshev series stays tame there (T_60(1.002) ~ 22).
PHASE_MARGIN = 1e-3
#: Decoupling matrices with a reciprocal condition number below this are singular.
DECOUPLING_RCOND = 1e-10


class DecouplingSingular(SynthError, ValueError):
    """The decoupling matrix L_g L_f z is singular (or nearly) at a state."""


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only copy of ``a`` (controller parameters are values)."""
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


def _rcond(A: np.ndarray) -> float:
    """LAPACK's 1-norm reciprocal condition estimate (far cheaper than an SVD); 0 if singular."""
    if not np.all(np.isfinite(A)):
        return 0.0
    lu, _, info = lapack.dgetrf(A)
    if info != 0:
        return 0.0
    rcond, _ = lapack.dgecon(lu, np.linalg.norm(A, 1), norm="1")
    return float(rcond)


def output_gains(settling_time: float = SETTLING_TIME) -> tuple[float, float]:
    """Gains ``(k0, k1)`` of critically damped output dynamics with a 2 % settling time.

    For a double pole at -lam, |z(t)|/|z(0)| = (1 + lam t) exp(-lam t) from rest; it falls
    to 2 % at lam t = 5.8335, so lam = 5.8335 / settling_time, k1 = 2 lam, k0 = lam^2.
    """
    s = brentq(lambda s: (1.0 + s) * math.exp(-s) - 0.02, 1.0, 20.0, xtol=1e-14)
    lam = s / settling_time
    return lam * lam, 2.0 * lam


def mirror_output_matrix(H: np.ndarray, S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Output matrix of the mirrored domain: ``H_L = S_u H_R S`` (S an involution).

    If the left step is the mirror of the right one (q_L = S q_R, u_L = S_u u_R with
    S_u = B^T S B the mirror of the actuated joints), then z_L(S q) = S_u z_R(q).
    """
    S_u = B.T @ S @ B
    return np.asarray(S_u @ H @ S)


@dataclass(frozen=True)
class PhaseCurve:
    """q*(tau) of one domain as a Chebyshev series on the step's phase range.

    The controller also needs dq*/dtau and d2q*/dtau2; they are the exact derivatives of
    this one series (so z, dz and ddz stay consistent off the orbit too). Outside the
    range (a perturbed step that lands late or early) the curve continues along the
    series' tangent at the nearer end: HZD practice extends virtual
    constraints smoothly past the step, and the raw series of degree 60 would swing
    wildly there and make the decoupling matrix singular.

    Attributes:
        tau_start: Phase at the start of the step (rad).
        tau_end: Phase at the end of the step (rad).
        coefficients: ``(n_q, K)`` Chebyshev coefficients in the normalized phase
            s = (2 tau - tau_start - tau_end) / (tau_end - tau_start) in [-1, 1].
    """

    tau_start: float
    tau_end: float
    coefficients: np.ndarray

    @property
    def degree(self) -> int:
        """Degree of the series (K - 1)."""
        return int(self.coefficients.shape[1]) - 1

    def series(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(n_q, K)`` coefficients of q*, dq*/dtau and d2q*/dtau2 (zero-padded)."""
        K = self.coefficients.shape[1]
        D = chebyshev_derivative_matrix(K) * (2.0 / (self.tau_end - self.tau_start))
        first = self.coefficients @ D
        return self.coefficients, first, first @ D

    def __call__(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q*, dq*/dtau, d2q*/dtau2)`` at phase ``tau``, each ``(n_q,)``.

        Beyond the phase range and its margin ``PHASE_MARGIN``: the tangent of the
        series at the nearer widened end, ``d2q*/dtau2 = 0`` (as
        :func:`chebyshev_series_function`).
        """
        lo, hi = sorted((self.tau_start, self.tau_end))
        margin = PHASE_MARGIN * (hi - lo)
        end = min(max(tau, lo - margin), hi + margin)
        s = (2.0 * end - self.tau_start - self.tau_end) / (self.tau_end - self.tau_start)
        q, d1, d2 = (np.asarray(chebyshev.chebval(s, c.T)) for c in self.series())
        h = tau - end
        return q + h * d1, d1, d2 if h == 0 else np.zeros_like(d2)

    def flat(self) -> np.ndarray:
        """The compiled controller's input C: the coefficients, column-major."""
        return np.asarray(self.coefficients.ravel(order="F"))

    def mirrored(self, S: np.ndarray) -> PhaseCurve:
        """The curve ``S q*(tau)`` (the other leg's step of a symmetric gait)."""
        return PhaseCurve(self.tau_start, self.tau_end, S @ self.coefficients)

    @staticmethod
    def nodes(tau_start: float, tau_end: float, degree: int) -> np.ndarray:
        """Chebyshev points of the first kind mapped to the phase range (rad)."""
        k = np.arange(degree + 1)
        s = np.cos(np.pi * (k + 0.5) / (degree + 1))
        return 0.5 * (tau_start + tau_end) + 0.5 * (tau_end - tau_start) * s

    @classmethod
    def interpolate(cls, tau_start: float, tau_end: float, q_at_nodes: np.ndarray) -> PhaseCurve:
        """Chebyshev interpolant through ``q_at_nodes`` ``(K, n_q)`` taken at ``nodes``."""
        K = q_at_nodes.shape[0]
        tau = cls.nodes(tau_start, tau_end, K - 1)
        s = (2.0 * tau - tau_start - tau_end) / (tau_end - tau_start)
        coefficients = chebyshev.chebfit(s, q_at_nodes, K - 1).T
        return cls(float(tau_start), float(tau_end), np.ascontiguousarray(coefficients))


@functools.lru_cache(maxsize=8)
def chebyshev_derivative_matrix(K: int) -> np.ndarray:
    """``(K, K)`` D, read-only: ``c @ D`` is the s-derivative of the Chebyshev series ``c``.

    ``c`` is ``(rows, K)``; the product's last column is zero. One product instead of
    ``chebder``'s loop over the terms (~0.3 ms a curve; the stepper packs one for every
    simulation, :func:`synth.sim.loops.series_block`).
    """
    D = np.zeros((K, K))
    D[:, : K - 1] = chebyshev.chebder(np.eye(K), axis=0).T
    D.flags.writeable = False
    return D


def chebyshev_series_function(n: int, K: int) -> ca.Function:
    """SX function (tau, C (n K), range (2)) -> (q*, dq*/dtau, d2q*/dtau2).

    On the phase range, widened by ``PHASE_MARGIN`` of its length at both ends, the
    series and its exact derivatives (CasADi's, in tau). Beyond (a late or early
    touchdown) the curve continues along its tangent at the widened end
    (:meth:`PhaseCurve.__call__` does the same): q* and dq*/dtau continuous, so the
    outputs z and dz/dt are, and d2q*/dtau2 = 0, so the feedforward stays bounded and
    the decoupling matrix H (I - dq*/dtau dtau/dq) M^-1 B keeps its end value's form,
    where the degree-K series itself would grow like T_K(s). The margin keeps the orbit,
    whose phase runs exactly over the range, and its neighbourhood inside the analytic
    series, so the Poincare map stays smooth there. A bounded alternative that also holds
    q* and dq*/dtau continuous, ``q_e + w (1 - e^(-h/w)) dq*_e`` (the leg stops, ``w`` a
    tenth of the range), made biped3d's stored design far less robust: pushes
    306/336/512/150 N -> 88/23/115/120 N and survival at 3e-2 85-95 % -> 45 %
    (``synth robustness``, n 10): a late touchdown needs the swing leg to keep going.
    """
    t = ca.SX.sym("t")
    C = ca.SX.sym("C", n * K)
    rng = ca.SX.sym("range", 2)
    scale = 2 / (rng[1] - rng[0])  # ds/dtau
    s = (2 * t - rng[0] - rng[1]) / (rng[1] - rng[0])
    # T_k and its s-derivatives by their own three-term recurrences, shared by the n
    # rows (the compiled field's largest single term: AD of the series costs ~30 % more)
    two_s = 2 * s
    T, dT, ddT = [ca.SX(1), s], [ca.SX(0), ca.SX(1)], [ca.SX(0), ca.SX(0)]
    for _ in range(2, K):
        ddT.append(4 * dT[-1] + two_s * ddT[-1] - ddT[-2])
        dT.append(2 * T[-1] + two_s * dT[-1] - dT[-2])
        T.append(two_s * T[-1] - T[-2])
    coefficients = ca.reshape(C, n, K)
    q = ca.mtimes(coefficients, ca.vertcat(*T[:K]))
    d1 = scale * ca.mtimes(coefficients, ca.vertcat(*dT[:K]))
    d2 = scale**2 * ca.mtimes(coefficients, ca.vertcat(*ddT[:K]))
    inside = ca.Function("phase_series", [t, C, rng], [q, d1, d2])
    tau = ca.SX.sym("tau")
    margin = PHASE_MARGIN * ca.fabs(rng[1] - rng[0])
    end = ca.fmin(ca.fmax(tau, ca.fmin(rng[0], rng[1]) - margin), ca.fmax(rng[0], rng[1]) + margin)
    q_end, d1_end, d2_end = inside(end, C, rng)
    h = tau - end  # zero on the widened range
    return ca.Function(
        "phase_curve",
        [tau, C, rng],
        [q_end + h * d1_end, d1_end, ca.if_else(h == 0, d2_end, ca.SX.zeros(n))],
        ["tau", "C", "range"],
        ["qs", "dqs", "ddqs"],
    )


def control_expressions(
    model: GeneratedModel,
    domain: str,
    K: int,
    x: Any,
    xi: Any,
    C: Any,
    rng: Any,
    gains: Any,
    p: Any,
    *,
    symbolic_solve: bool = False,
    series_values: bool = False,
) -> dict[str, Any]:
    """Symbolic closed loop at state ``x``: dx, u, z, dz, decoupling.

    Works on MX (linear solves by QR at run time, the compiled path) or, with
    ``symbolic_solve``, on SX with symbolic solves (SX graphs cannot hold the QR linear
    solver; the variational equations differentiate this form): the mass matrix by
    LDLᵀ, the decoupling matrix by CasADi's ``solve`` (:mod:`synth.control.linear_solves`).
    Parameters may be symbols or numbers (DM). With ``series_values``, ``C`` holds the
    outputs' curve at this state's phase, ``(H q*, H q*', H q*'')`` ``(3 n_u,)`` (q*' in
    tau), and ``rng`` is unused: the compiled stepper evaluates the series itself
    (:mod:`synth.sim.loops`), as :func:`chebyshev_series_function` defines it.
    """
    n, m = model.n_q, model.n_u
    F = model.casadi
    q, dq = x[:n], x[n:]
    tau, dtau, bias = F[f"phase_terms_{domain}"](q, dq)
    H = ca.reshape(xi, m, n)  # vec(H) stacks columns, as CasADi's reshape reads them
    # H q*, H q*', H q*'' (m-vectors): A = H - (H q*') dtau/dq is then an outer product
    # instead of H times an n x n matrix
    if series_values:
        H_qs, H_dqs, H_ddqs = C[:m], C[m : 2 * m], C[2 * m :]
    else:
        qs, dqs, ddqs = chebyshev_series_function(n, K)(tau, C, rng)
        H_qs, H_dqs, H_ddqs = ca.mtimes(H, qs), ca.mtimes(H, dqs), ca.mtimes(H, ddqs)
    tau_rate = ca.mtimes(dtau, dq)
    z = ca.mtimes(H, q) - H_qs
    dz = ca.mtimes(H, dq) - H_dqs * tau_rate
    A = H - ca.mtimes(H_dqs, dtau)
    b = -(H_ddqs * tau_rate**2 + H_dqs * bias)

    Y = mass_solve(
        F[f"M_{domain}"](q), ca.horzcat(ca.DM(model.B), F[f"h_{domain}"](q, dq, p)), symbolic_solve
    )
    decoupling = ca.mtimes(A, Y[:, :m])
    lf2 = b - ca.mtimes(A, Y[:, m])
    u = general_solve(decoupling, -lf2 - gains[1] * dz - gains[0] * z, symbolic_solve)
    ddq = ca.mtimes(Y[:, :m], u) - Y[:, m]
    return {"dx": ca.vertcat(dq, ddq), "u": u, "z": z, "dz": dz, "decoupling": decoupling}


def controller_symbols(
    model: GeneratedModel, K: int, symbol: Any = ca.MX, *, series_values: bool = False
) -> dict[str, Any]:
    """Symbolic inputs of the controller: xi, C, range, gains, p (see closed_loop_function).

    ``symbol``: ``casadi.MX`` (default) or ``casadi.SX``. C has ``n_q K`` entries; with
    ``series_values`` it is ``series`` ``(3 n_u,)`` and there is no range (see
    :func:`control_expressions`).
    """
    curve = (
        {"series": symbol.sym("series", 3 * model.n_u)}
        if series_values
        else {"C": symbol.sym("C", model.n_q * K), "range": symbol.sym("range", 2)}
    )
    return {
        "xi": symbol.sym("xi", model.n_u * model.n_q),
        **curve,
        "gains": symbol.sym("gains", 2),
        "p": symbol.sym("p", 1),
    }


def closed_loop_function(
    model: GeneratedModel,
    domain: str,
    K: int,
    *,
    symbolic_solve: bool = False,
    series_values: bool = False,
) -> ca.Function:
    """MX ``F(x, xi, C, range, gains, p) -> (dx, u, z, dz, decoupling)`` of ``domain``.

    Shapes: x (n_x), xi (n_u * n_q), C (n_q K: ``PhaseCurve.flat``), range (2),
    gains (k0, k1), p (1). With ``symbolic_solve`` an SX function with symbolic solves;
    with ``series_values`` ``F(x, xi, series, gains, p)``, series (3 n_u) the outputs'
    curve at x's phase (see :func:`control_expressions`; both together are the compiled
    stepper's form).
    """
    symbol: Any = ca.SX if symbolic_solve else ca.MX
    x = symbol.sym("x", 2 * model.n_q)
    s = controller_symbols(model, K, symbol, series_values=series_values)
    curve = s.get("series", s.get("C"))
    e = control_expressions(
        model, domain, K, x, s["xi"], curve, s.get("range"), s["gains"], s["p"],
        symbolic_solve=symbolic_solve, series_values=series_values,
    )  # fmt: skip
    names = ["dx", "u", "z", "dz", "decoupling"]
    return ca.Function(
        f"closed_loop_{domain}", [x, *s.values()], [e[k] for k in names], ["x", *s], names
    )


def compiled_closed_loop(
    model: GeneratedModel, domain: str, K: int, options: dict[str, Any] | None = None
) -> ca.Function:
    """The compiled ``closed_loop_function`` of ``domain`` for series length ``K``.

    Cached by content hash; ``options`` go to ``casadi.external`` (``{"enable_fd": True}``
    inside an integrator that builds, but never uses, derivatives).
    """
    return compiled_function(
        model,
        f"closed_loop_{domain}",
        f"{domain}:{K}",
        lambda: closed_loop_function(model, domain, K),
        Path(__file__),
        options,
    )


class VirtualConstraintController:
    """I-O linearizing virtual-constraint feedback Gamma_v(x, xi_v) for every domain.

    A value: its parameters cannot be changed in place (the arrays are read-only and the
    mappings immutable); :meth:`with_parameters` returns a new controller. Compiled
    functions and their fixed inputs are cached beside the parameters, never stale.

    Args:
        model: The generated model.
        curves: q*(tau) of each domain.
        xi: vec(H_v) of each domain, ``(n_u * n_q,)`` column-major.
        gains: ``(k0, k1)``; default from :func:`output_gains`.
        p: Model parameters ``(slope,)``; default the model's.
    """

    def __init__(
        self,
        model: GeneratedModel,
        curves: Mapping[str, PhaseCurve],
        xi: Mapping[str, np.ndarray],
        gains: tuple[float, float] | np.ndarray | None = None,
        p: np.ndarray | None = None,
    ) -> None:
        if model.n_u == 0:
            raise InvalidInput(f"{model.name}: has no actuators; no virtual constraints")
        self.model = model
        self.curves: Mapping[str, PhaseCurve] = MappingProxyType(dict(curves))
        xi_arrays = {d: _frozen(np.asarray(v, dtype=float).ravel()) for d, v in xi.items()}
        for d in model.domains:
            if d not in self.curves or d not in xi_arrays:
                raise InvalidInput(f"{model.name}: no phase curve or xi for domain {d!r}")
            if xi_arrays[d].shape != (model.n_u * model.n_q,):
                raise InvalidInput(
                    f"{model.name}: xi[{d!r}] must have {model.n_u * model.n_q} entries, "
                    f"got {xi_arrays[d].size}"
                )
        self.xi: Mapping[str, np.ndarray] = MappingProxyType(xi_arrays)
        self.gains = _frozen(np.array(gains if gains is not None else output_gains(), dtype=float))
        self.p = _frozen(
            model.default_p if p is None else np.atleast_1d(np.asarray(p, dtype=float))
        )
        self._functions: dict[tuple[str, int], ca.Function] = {}
        self._fast_calls: dict[str, FastCall] = {}
        self._rhs_calls: dict[str, FastCall] = {}
        self._static: dict[str, list[np.ndarray]] = {}

    def with_parameters(
        self,
        xi: Mapping[str, np.ndarray] | None = None,
        gains: tuple[float, float] | np.ndarray | None = None,
        curves: Mapping[str, PhaseCurve] | None = None,
    ) -> VirtualConstraintController:
        """A new controller with the given parameters replaced (the others kept)."""
        return VirtualConstraintController(
            self.model,
            self.curves if curves is None else curves,
            self.xi if xi is None else xi,
            self.gains if gains is None else gains,
            self.p,
        )

    @staticmethod
    def actuated_selection(model: GeneratedModel) -> np.ndarray:
        """Xi of H = B^T: the outputs are the actuated joints (paper sec. 6.3, xi_0)."""
        return np.asarray(model.B.T).ravel(order="F")

    def function(self, domain: str) -> ca.Function:
        """The compiled closed-loop function of ``domain`` (see ``closed_loop_function``)."""
        K = self.curves[domain].coefficients.shape[1]
        key = (domain, K)
        if key not in self._functions:
            self._functions[key] = compiled_closed_loop(self.model, domain, K)
        return self._functions[key]

    def parameter_arguments(self, domain: str) -> list[np.ndarray]:
        """The fixed inputs of the compiled function after ``x``: xi, C, range, gains, p."""
        static = self._static.get(domain)
        if static is None:  # flattened once: they do not change between calls
            curve = self.curves[domain]
            static = [
                self.xi[domain],
                curve.flat(),
                np.array([curve.tau_start, curve.tau_end]),
                self.gains,
                self.p,
            ]
            self._static[domain] = static
        return static

    def _args(self, domain: str, x: np.ndarray, xi: np.ndarray | None) -> list[np.ndarray]:
        """Inputs of the compiled function: x, then xi, C, range, gains, p."""
        static = self.parameter_arguments(domain)
        if xi is not None:
            return [x, np.asarray(xi, dtype=float).ravel(), *static[1:]]
        return [x, *static]

    def _fast(self, domain: str) -> FastCall:
        fast = self._fast_calls.get(domain)
        if fast is None:
            fast = FastCall(self.function(domain))
            self._fast_calls[domain] = fast
        return fast

    def evaluate(
        self, domain: str, x: np.ndarray, xi: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """All closed-loop quantities at ``x``: dx, u, z, dz, decoupling (numpy)."""
        out = self._fast(domain)(*self._args(domain, x, xi))
        names = ("dx", "u", "z", "dz", "decoupling")
        result = dict(zip(names, out, strict=True))
        for n in ("dx", "u", "z", "dz"):
            result[n] = result[n].ravel()
        return result

    def control(self, domain: str, x: np.ndarray, xi: np.ndarray | None = None) -> np.ndarray:
        """Torques Gamma_v(x, xi) (N m), ``(n_u,)``; raises DecouplingSingular."""
        r = self.evaluate(domain, x, xi)
        self._check(domain, x, r["decoupling"])
        return r["u"]

    def rhs(self, domain: str, x: np.ndarray) -> np.ndarray:
        """Closed-loop state derivative ``(n_x,)`` (no singularity check: fast path)."""
        fast = self._rhs_calls.get(domain)
        if fast is None:  # its own instance: the fixed inputs are written once
            fast = FastCall(self.function(domain))
            for i, value in enumerate(self._args(domain, x, None)):
                fast.set(i, value)
            self._rhs_calls[domain] = fast
        fast.set(0, x)
        return fast.run((0,))[0].ravel()

    def simulation_options(self) -> dict[str, Any]:
        """``control``, ``vector_field`` and ``p`` of :func:`synth.sim.hybrid.simulate`.

        The vector field is the compiled closed loop; states are ``(n_x,)``. ``p`` is the
        plant's parameters the field assumes (this controller's).
        """
        return {
            "control": lambda d, _t, x: self.control(d, x),
            "vector_field": lambda d, _t, x: self.rhs(d, x),
            "p": self.p,
        }

    def _check(self, domain: str, x: np.ndarray, decoupling: np.ndarray) -> None:
        rcond = _rcond(decoupling)
        if not rcond > DECOUPLING_RCOND:
            raise self.singular_decoupling(domain, x, rcond)

    def singular_decoupling(self, domain: str, x: np.ndarray, rcond: float) -> DecouplingSingular:
        """The error for a decoupling matrix with reciprocal condition ``rcond`` at ``x``."""
        tau = self.model.phase(domain, x[: self.model.n_q])
        return DecouplingSingular(
            f"{self.model.name}: decoupling matrix L_g L_f z of domain {domain!r} is "
            f"singular at phase tau = {tau:.6f} rad (reciprocal condition {rcond:.1e})"
        )

    def check_decoupling(self, domain: str, states: np.ndarray) -> float:
        """Smallest reciprocal condition number of L_g L_f z over ``states`` ``(N, n_x)``.

        Raises:
            DecouplingSingular: at the first state where it is singular (names the phase).
        """
        worst = math.inf
        for x in states:
            dec = self.evaluate(domain, x)["decoupling"]
            self._check(domain, x, dec)
            worst = min(worst, _rcond(dec))
        return worst
