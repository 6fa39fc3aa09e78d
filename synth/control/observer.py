"""Full-order observers and the augmented closed loop (paper eqs. 5, 9-11 and 50).

The plant is driven by the virtual-constraint feedback evaluated at the *estimate*::

    dx/dt    = f(x) + g(x) Gamma(x_hat, xi)
    dx_hat/dt = f(x_hat) + g(x_hat) Gamma(x_hat, xi) + L (y - h(x_hat)),  L = L0 / eps

with y = h(x) the measurements: (yaw,) roll and pitch of chosen bodies (IMUs), and
optionally their gyros' rate about the world vertical. At the plant's impacts (detected
by contact sensing) the estimate is reset with the same impact map, x_hat+ =
Delta(x_hat-). The observer parameters are eta = (vec L0, eps), 271 for
biped3d with 15 IMU angles. The augmented state is x_a = (x, e) with e = x - x_hat.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from modelgen.runtime import FastCall, GeneratedModel
from synth.control.compiled import compiled_functions
from synth.control.linear_solves import mass_solve
from synth.control.virtual_constraints import (
    VirtualConstraintController,
    control_expressions,
    controller_symbols,
)
from synth.errors import InvalidInput

__all__ = [
    "EULER_COMPONENTS",
    "IMU_BODIES",
    "MEASUREMENT_COMPONENTS",
    "PAPER_VELOCITY_ERROR",
    "RATE_COMPONENTS",
    "high_gain_L0",
    "high_gain_directions",
    "high_gain_observer",
    "velocity_error_start",
    "MeasurementModel",
    "Observer",
    "augmented_function",
    "ObserverGains",
]

#: Bodies carrying the paper's five IMUs on biped3d (sec. 6.4).
IMU_BODIES = ("torso", "right_femur", "left_femur", "right_tibia", "left_tibia")
#: Order of the angles of each body in ``body_euler``: R = Rz(yaw) Ry(roll) Rx(pitch).
EULER_COMPONENTS = ("yaw", "roll", "pitch")
#: Rates a body can report: its angular rate about the world z axis (a gyro).
RATE_COMPONENTS = ("yaw_rate",)
#: Everything a body can report (:class:`MeasurementModel`).
MEASUREMENT_COMPONENTS = EULER_COMPONENTS + RATE_COMPONENTS
#: The paper's initial error of every velocity estimate, a fraction of the true velocity
#: (sec. 6.4, fig. 2); :func:`velocity_error_start` applies it in either direction.
PAPER_VELOCITY_ERROR = 0.9


@dataclass(frozen=True)
class MeasurementModel:
    """IMU-like measurements of chosen bodies, ``y = h(x)``: Euler angles and the yaw rate.

    Each body reports the same ``components``: any of ``EULER_COMPONENTS`` (rad, functions
    of ``q``) and ``"yaw_rate"``, the body's angular rate about the world z axis (rad/s,
    a gyro's world-vertical component): with ``R`` the body's rotation and ``dR/dt =
    sum_j dR/dq_j dq_j``, ``omega_z = (dR/dt R^T)[1, 0]``, linear in ``dq``. A rotation of
    the whole robot about the world vertical leaves ``omega_z`` unchanged, so the yaw rate
    does not depend on the yaw position (Proposition 1 holds with it).

    Attributes:
        bodies: Body names, in output order.
        components: What each body reports, a subset of ``MEASUREMENT_COMPONENTS``.
    """

    bodies: tuple[str, ...]
    components: tuple[str, ...] = EULER_COMPONENTS

    def __post_init__(self) -> None:
        unknown = [c for c in self.components if c not in MEASUREMENT_COMPONENTS]
        if unknown or not self.components or len(set(self.components)) < len(self.components):
            raise InvalidInput(
                f"measurement components must be distinct names among "
                f"{', '.join(MEASUREMENT_COMPONENTS)}, got {', '.join(self.components) or 'none'}"
            )

    @property
    def size(self) -> int:
        """Number of measured signals, zeta."""
        return len(self.bodies) * len(self.components)

    @property
    def rate_channels(self) -> tuple[bool, ...]:
        """Per output: whether it is a rate (a function of ``dq``), not an angle."""
        return tuple(c in RATE_COMPONENTS for _ in self.bodies for c in self.components)

    def expression(self, model: GeneratedModel, x: Any) -> Any:
        """Symbolic ``h(x)`` ``(zeta,)`` at a state ``x = (q, dq)`` ``(n_x,)`` (SX or MX)."""
        names = list(model.bodies)
        for body in self.bodies:
            if body not in names:
                raise InvalidInput(f"{model.name}: unknown body {body!r} (have {names})")
        euler = model.casadi["body_euler"](x[: model.n_q])
        rates = _yaw_rate_function(model)(x) if "yaw_rate" in self.components else []
        parts: list[Any] = []
        for body in self.bodies:
            k = names.index(body)
            for c in self.components:
                parts.append(rates[k] if c == "yaw_rate" else euler[k][EULER_COMPONENTS.index(c)])
        return ca.vertcat(*parts)

    def function(self, model: GeneratedModel) -> ca.Function:
        """CasADi ``h(x) -> y`` (``x = (q, dq)``)."""
        x = ca.SX.sym("x", model.n_x)
        return ca.Function("measurement", [x], [self.expression(model, x)], ["x"], ["y"])

    def directions(self, model: GeneratedModel, q: np.ndarray) -> np.ndarray:
        """What each output measures to first order, ``(zeta, n_q)``, at ``q``.

        An angle's row is ``dh/dq``; a rate's is ``dh/d(dq)`` (a rate is linear in
        ``dq``, so its row depends on ``q`` only). This is the ``C`` of the high-gain
        observer (:func:`high_gain_L0`): an angle's error corrects the positions and
        velocities along its row's pseudo-inverse, a rate's the velocities.
        """
        x = ca.SX.sym("x", model.n_x)
        n = model.n_q
        J = ca.jacobian(self.expression(model, x), x)
        rows = [J[i, n:] if rate else J[i, :n] for i, rate in enumerate(self.rate_channels)]
        at = np.concatenate([np.asarray(q, dtype=float), np.zeros(n)])  # rate rows: dq-free
        return np.array(ca.Function("directions", [x], [ca.vertcat(*rows)])(at))

    def key(self) -> str:
        """Text that identifies this measurement model in cache keys."""
        return ",".join(self.bodies) + "|" + ",".join(self.components)


@functools.cache
def _yaw_rate_function(model: GeneratedModel) -> ca.Function:
    """SX ``x -> omega_z`` of every body of ``model`` ``(n_bodies,)``, rad/s."""
    n = model.n_q
    x = ca.SX.sym("x", model.n_x)
    velocity = ca.vertcat(x[n:], ca.SX.zeros(n))  # d/dt along (dq, 0)
    rates = []
    for R in model.casadi["body_rotations"](x[:n]):
        dR = ca.reshape(ca.jtimes(ca.vec(R), x, velocity), 3, 3)
        rates.append(ca.dot(dR[1, :], R[0, :]))  # (dR R^T)[1, 0]
    return ca.Function("yaw_rates", [x], [ca.vertcat(*rates)])


def augmented_function(
    model: GeneratedModel,
    domain: str,
    K: int,
    measurement: MeasurementModel,
    *,
    symbolic_solve: bool = False,
    series_values: bool = False,
) -> ca.Function:
    """MX ``F(x, x_hat, xi, C, range, gains, p, L0, eps) -> (dx, dx_hat, u, y_error)``.

    Shapes: x, x_hat (n_x); L0 (n_x * zeta, column-major vec); eps (1); others as in
    ``closed_loop_function``. ``u`` is Gamma(x_hat, xi). ``symbolic_solve`` and
    ``series_values`` as there (together the compiled stepper's form: then C and range
    are ``series``, the outputs' curve at x_hat's phase).
    """
    n = model.n_q
    symbol: Any = ca.SX if symbolic_solve else ca.MX
    x = symbol.sym("x", 2 * n)
    x_hat = symbol.sym("x_hat", 2 * n)
    s = controller_symbols(model, K, symbol, series_values=series_values)
    L0 = symbol.sym("L0", 2 * n * measurement.size)
    eps = symbol.sym("eps", 1)
    est = control_expressions(
        model, domain, K, x_hat, s["xi"], s.get("series", s.get("C")), s.get("range"),
        s["gains"], s["p"], symbolic_solve=symbolic_solve, series_values=series_values,
    )  # fmt: skip
    u = est["u"]
    F = model.casadi
    q, dq = x[:n], x[n:]
    rhs = ca.mtimes(ca.DM(model.B), u) - F[f"h_{domain}"](q, dq, s["p"])
    M = F[f"M_{domain}"](q)
    ddq = mass_solve(M, rhs, symbolic_solve)
    y_error = measurement.expression(model, x) - measurement.expression(model, x_hat)
    # L y = (L0 y) / eps: 2 n divisions instead of one per gain entry
    dx_hat = est["dx"] + ca.mtimes(ca.reshape(L0, 2 * n, measurement.size), y_error) / eps
    return ca.Function(
        f"augmented_{domain}",
        [x, x_hat, *s.values(), L0, eps],
        [ca.vertcat(dq, ddq), dx_hat, u, y_error],
        ["x", "x_hat", *s, "L0", "eps"],
        ["dx", "dx_hat", "u", "y_error"],
    )


@dataclass(frozen=True, eq=False)
class ObserverGains:
    """Observer gains of every domain: ``L_v = L0_v / eps_v`` (paper eq. 50).

    Attributes:
        L0: ``(n_x, zeta)`` gain matrix of each domain (read-only).
        eps: High-gain parameter of each domain, > 0.
    """

    L0: Mapping[str, np.ndarray]
    eps: Mapping[str, float]

    def __post_init__(self) -> None:
        L0 = {}
        for d, v in self.L0.items():
            a = np.array(v, dtype=float)
            if a.ndim != 2:
                raise InvalidInput(f"observer gain L0[{d!r}] must be a matrix, got {a.shape}")
            a.flags.writeable = False
            L0[d] = a
        eps = {d: float(v) for d, v in self.eps.items()}
        if set(L0) != set(eps):
            raise InvalidInput(f"observer gains: L0 domains {sorted(L0)} != eps {sorted(eps)}")
        for d, e in eps.items():
            if not e > 0:
                raise InvalidInput(f"observer gains: eps[{d!r}] must be > 0, got {e}")
        object.__setattr__(self, "L0", MappingProxyType(L0))
        object.__setattr__(self, "eps", MappingProxyType(eps))

    @classmethod
    def uniform(cls, L0: np.ndarray, eps: float, domains: Any) -> ObserverGains:
        """The same ``(L0, eps)`` in every domain of ``domains``."""
        return cls({d: L0 for d in domains}, {d: eps for d in domains})

    def L(self, domain: str) -> np.ndarray:
        """``L_v = L0_v / eps_v`` ``(n_x, zeta)``."""
        return self.L0[domain] / self.eps[domain]

    def eta(self, domain: str) -> np.ndarray:
        """Observer parameters eta = (vec L0, eps) of ``domain`` (column-major vec)."""
        return np.concatenate([self.L0[domain].ravel(order="F"), [self.eps[domain]]])


class Observer:
    """Observer-based output feedback: controller + measurement model + gains.

    A value like the controller: :meth:`with_gains` returns a new observer.

    Args:
        controller: The virtual-constraint controller (its xi, curves, gains, p).
        measurement: What is measured.
        gains: The observer gains of every domain.
    """

    def __init__(
        self,
        controller: VirtualConstraintController,
        measurement: MeasurementModel,
        gains: ObserverGains,
    ) -> None:
        self.controller = controller
        self.model = controller.model
        self.measurement = measurement
        self.gains = gains
        n_x, zeta = self.model.n_x, measurement.size
        for d in self.model.domains:
            if d not in gains.L0:
                raise InvalidInput(f"{self.model.name}: no observer gain for domain {d!r}")
            if gains.L0[d].shape != (n_x, zeta):
                raise InvalidInput(
                    f"{self.model.name}: observer gain L0[{d!r}] must be ({n_x}, {zeta}), "
                    f"got {gains.L0[d].shape}"
                )
        self._functions: dict[str, ca.Function] = {}
        self._fast: dict[str, FastCall] = {}
        self._rhs_calls: dict[str, FastCall] = {}

    def with_gains(self, gains: ObserverGains) -> Observer:
        """A new observer with ``gains`` (same controller and measurements)."""
        return Observer(self.controller, self.measurement, gains)

    def with_controller(self, controller: VirtualConstraintController) -> Observer:
        """A new observer feeding ``controller`` (same measurements and gains)."""
        return Observer(controller, self.measurement, self.gains)

    def function(self, domain: str) -> ca.Function:
        """The compiled augmented closed loop of ``domain`` (every domain compiles at once)."""
        if domain not in self._functions:
            domains = list(self.controller.curves)
            functions = []
            for d in domains:
                K = self.controller.curves[d].coefficients.shape[1]
                build = functools.partial(augmented_function, self.model, d, K, self.measurement)
                functions.append((f"augmented_{d}", f"{d}:{K}:{self.measurement.key()}", build))
            compiled = compiled_functions(self.model, functions, Path(__file__))
            self._functions.update(zip(domains, compiled, strict=True))
        return self._functions[domain]

    def evaluate(self, domain: str, x: np.ndarray, x_hat: np.ndarray) -> dict[str, np.ndarray]:
        """dx, dx_hat, u (torques from the estimate) and y - h(x_hat) at a state pair."""
        fast = self._fast.get(domain)
        if fast is None:
            fast = FastCall(self.function(domain))
            self._fast[domain] = fast
        controller_args = self.controller.parameter_arguments(domain)
        L0, eps = self.gains.L0[domain].ravel(order="F"), self.gains.eps[domain]
        out = fast(x, x_hat, *controller_args, L0, eps)
        names = ("dx", "dx_hat", "u", "y_error")
        return {k: o.ravel() for k, o in zip(names, out, strict=True)}

    def simulation_options(self) -> dict[str, Any]:
        """``control``, ``vector_field`` and ``p`` of :func:`synth.sim.hybrid.simulate`.

        States are ``(x, x_hat)`` ``(2 n_x,)``; the plant is driven by ``Gamma(x_hat)``;
        ``p`` is the controller's parameters, which the field gives plant and estimate.
        """
        n_x, ctl = self.model.n_x, self.controller
        return {
            "control": lambda d, _t, xa: ctl.control(d, xa[n_x:]),
            "vector_field": lambda d, _t, xa: self.rhs(d, xa),
            "p": ctl.p,
        }

    def rhs(self, domain: str, x_aug: np.ndarray) -> np.ndarray:
        """Derivative of the stacked state ``(x, x_hat)``, ``(2 n_x,)``."""
        n_x = self.model.n_x
        fast = self._rhs_calls.get(domain)
        if fast is None:  # its own instance: the fixed inputs are written once
            fast = FastCall(self.function(domain))
            fixed = list(self.controller.parameter_arguments(domain))
            fixed += [self.gains.L0[domain].ravel(order="F"), np.array([self.gains.eps[domain]])]
            for i, value in enumerate(fixed, start=2):
                fast.set(i, value)
            self._rhs_calls[domain] = fast
        fast.set(0, x_aug[:n_x])
        fast.set(1, x_aug[n_x:])
        dx, dx_hat = fast.run((0, 1))
        return np.concatenate([dx.ravel(), dx_hat.ravel()])


def high_gain_L0(
    C: np.ndarray, bandwidth: float, rates: Sequence[bool] | None = None
) -> np.ndarray:
    """The high-gain observer's ``L0`` ``(n_x, zeta)``, for ``eps = 1``.

    With ``C`` ``(zeta, n_q)`` what each output measures (:meth:`MeasurementModel.directions`)
    and ``C+`` its pseudo-inverse, an angle's column of ``L0`` is ``[2 w C+; w^2 C+]`` and
    a rate's ``[0; w C+]``. With angles of full column rank the error dynamics linearize to
    e_q' = e_v - 2 w e_q, e_v' = -w^2 e_q + O(|df/dx| e): a double pole at -w (rad/s),
    stable when w is well above the walking dynamics' rates; a rate that measures a
    velocity directly adds e_v' = -w e_v along its row. With ``C`` rank deficient (e.g. no
    yaw angles measured) the pseudo-inverse leaves the unmeasured directions uncorrected:
    their error eigenvalues stay the plant's (the yaw's 1, which "modulo yaw" removes).

    Args:
        C: ``(zeta, n_q)``: ``dh/dq`` of an angle, ``dh/d(dq)`` of a rate.
        bandwidth: w, rad/s.
        rates: Per output whether it is a rate (:attr:`MeasurementModel.rate_channels`);
            ``None``: angles only.
    """
    Cp = np.linalg.pinv(np.asarray(C, dtype=float))
    rate = np.zeros(Cp.shape[1], dtype=bool) if rates is None else np.asarray(rates, dtype=bool)
    if rate.shape != (Cp.shape[1],):
        raise InvalidInput(f"high-gain L0: {rate.size} rate flags for {Cp.shape[1]} outputs")
    a = np.where(rate, 0.0, 2.0 * bandwidth)
    b = np.where(rate, bandwidth, bandwidth**2)
    return np.vstack([Cp * a, Cp * b])


def high_gain_directions(
    C: np.ndarray, n_x: int, rates: Sequence[bool] | None = None
) -> np.ndarray:
    """The span of the per-channel high-gain observers, plus the unmeasured velocities.

    ``L0 = [C+ diag(a); C+ diag(b) + N B]``: :func:`high_gain_L0` is a point of it; giving
    every measured channel its own pair ``(a_c, b_c)`` moves each channel's error poles
    without coupling the channels through ``L0`` (no peaking of one channel's estimate
    driven by another's error). ``N`` ``(n_q, k)`` spans the null space of the angles'
    rows of ``C``, the positions no angle measures to first order (e.g. the yaw without
    yaw angles, a gyro rate or not), and ``B`` ``(k, zeta)`` is free: the angles see
    those velocities only through the dynamics (the yaw rate moves roll and pitch), and
    these entries let every channel correct them. The positions along ``N`` stay
    uncorrected (a constant yaw error: stability modulo yaw). With angles of full column
    rank ``k = 0``.

    Args:
        C: ``(zeta, n_q)`` (:meth:`MeasurementModel.directions`) at a configuration.
        n_x: State dimension ``2 n_q``.
        rates: Per output whether it is a rate (:attr:`MeasurementModel.rate_channels`);
            ``None``: angles only.

    Returns:
        ``((2 + k) zeta, n_x, zeta)``: ``d L0 / d a_c`` for ``c < zeta``, then ``d L0 /
        d b_c``, then ``d L0 / d B[j, c]`` (``j`` major).
    """
    C = np.asarray(C, dtype=float)
    Cp = np.linalg.pinv(C)
    n_q, zeta = Cp.shape
    if n_x != 2 * n_q:
        raise InvalidInput(f"high-gain directions: n_x {n_x} != 2 n_q = {2 * n_q}")
    rate = np.zeros(zeta, dtype=bool) if rates is None else np.asarray(rates, dtype=bool)
    if rate.shape != (zeta,):
        raise InvalidInput(f"high-gain directions: {rate.size} rate flags for {zeta} outputs")
    angles = C[~rate]
    rank = np.linalg.matrix_rank(angles) if angles.size else 0
    N = np.linalg.svd(angles)[2][rank:].T if angles.size else np.eye(n_q)
    out = np.zeros(((2 + N.shape[1]) * zeta, n_x, zeta))
    for c in range(zeta):
        out[c, :n_q, c] = Cp[:, c]
        out[zeta + c, n_q:, c] = Cp[:, c]
        for j in range(N.shape[1]):
            out[(2 + j) * zeta + c, n_q:, c] = N[:, j]
    return out


def high_gain_observer(
    controller: VirtualConstraintController,
    measurement: MeasurementModel,
    q: np.ndarray,
    bandwidth: float,
    *,
    require_rank: bool = True,
) -> Observer:
    """Observer with :func:`high_gain_L0`, ``eps = 1``, the same in every domain.

    Args:
        controller: The controller the observer feeds.
        measurement: The measurement model; its angles must determine ``q`` (their
            ``dh/dq`` of full column rank at ``q``) unless ``require_rank`` is false.
        q: Configuration at which C (:meth:`MeasurementModel.directions`) is evaluated
            ``(n_q,)`` (e.g. the orbit's start).
        bandwidth: w, rad/s.
        require_rank: ``False`` accepts angles that leave a position unmeasured (e.g.
            the yaw without the IMU yaw angles, a yaw rate or not): its estimate is then
            never corrected.

    Raises:
        InvalidInput: The measurements do not determine ``q`` (one line).
    """
    model = controller.model
    C = measurement.directions(model, q)
    rates = measurement.rate_channels
    angles = C[~np.asarray(rates, dtype=bool)]
    rank = np.linalg.matrix_rank(angles) if angles.size else 0
    if require_rank and rank < model.n_q:
        raise InvalidInput(
            f"{model.name}: measurements {measurement.key()} do not determine q "
            f"(angles of rank {rank} < {model.n_q}); no high-gain observer"
        )
    L0 = high_gain_L0(C, bandwidth, rates)
    return Observer(controller, measurement, ObserverGains.uniform(L0, 1.0, model.domains))


def velocity_error_start(x: np.ndarray, fraction: float) -> np.ndarray:
    """The estimate of ``x = (q, v)`` with every velocity off by ``fraction``.

    ``x_hat = (q, (1 + fraction) v)``: positions exact, ``|v - v_hat| = |fraction| |v|``
    per coordinate. Both signs are meaningful: ``+0.9`` overestimates every velocity
    (1.9 v, the paper's fig. 2 walks), ``-0.9`` underestimates it (0.1 v, the design's
    nonlinear observer test). ``x`` is ``(2 n_q,)`` and is not changed.
    """
    x = np.asarray(x, dtype=float)
    x_hat = x.copy()
    x_hat[x.size // 2 :] *= 1.0 + fraction
    return x_hat
