r"""Event-based updates of the virtual constraints: a correction of q*(tau) at each step.

At the start of each step of domain ``d`` (the post-impact state ``x``, or the observer's
estimate), a parameter vector ``beta`` ``(m_beta,)`` (rad) is chosen and the domain's
phase curve becomes, for that step only,

    q*_d(tau) + sum_i beta_i E_d[:, j(i)] b_{k(i)}(s),   s in [-1, 1] the normalized phase

(:class:`~synth.control.virtual_constraints.PhaseCurve`), with ``E_d`` ``(n_q, n_joints)``
the unit directions of the corrected joints and ``b_k`` the shape terms

    b_k(s) = ((1 + s) / 2)^a_k ((1 - s) / 2)^c_k,    a_k >= 2.

Every term vanishes with zero slope at the step's start (``s = -1``): the outputs
``z = H (q - q*)`` and their rates do not jump when the correction switches on, and at
``beta = 0`` the orbit is unchanged. A term with ``c_k = 0`` reaches 1 at the step's end
(the probe ``((1 + s) / 2)^3`` moves the end configuration by ``beta``); one with
``c_k >= 1`` vanishes there too and shapes the middle of the step (e.g.
``((1 + s) / 2)^2 (1 - s) / 2``). With ``a_k >= 3`` the second derivative vanishes at
the start as well, so the feedforward ``d2q*/dtau2`` and the torques do not jump either;
an ``a_k = 2`` term (the mid-step term) changes the torques at the step's start. Each
term is a polynomial of degree ``a_k + c_k`` in ``s``, written exactly as Chebyshev
coefficients (dyadic rationals) and zero-padded to the curve's length ``K``. Beyond
the phase range the corrected curve continues along its tangent like any phase curve.

On a symmetric gait the cycle's alternate domains use the mirrored directions
``S E`` (``S`` the model's coordinate mirror, as
:meth:`~synth.control.virtual_constraints.PhaseCurve.mirrored` and the cycle's curves
do): one ``beta`` means the same correction on either leg, mirrored.

The law (:class:`EventUpdate`) is ``beta = c K_d (x - x*_d)`` with ``x*_d`` the orbit's
post-impact state of ``d`` and the scaling ``c = c_region c_peak``:

    c_region = min(1, 1 / sqrt(dx^T P_d dx)),    dx = x - x*_d,
    c_peak = min(1, beta_max / max_i |c_region (K_d dx)_i|).

Both keep ``beta``'s direction. ``P_d`` is the certified region ``{dx^T P_d dx <= 1}``
(an invariant ellipsoid of the design): inside it the law is linear; outside it ``beta``
is the linear law of the state's projection onto the region's boundary, so a large
perturbation gets a correction no larger than the certificate covers and the
continuous design carries it back. ``c_peak`` holds ``|beta_i| <= beta_max`` in any
case (without a region it is the only scaling). The compiled closed loops take the curve
coefficients as inputs, so an updated controller runs without a new compile.

Units: rad (beta, beta_max, joint angles), rad/s; ``K_d`` maps state deviations (rad,
rad/s) to rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.polynomial import chebyshev

from modelgen.runtime import GeneratedModel
from synth.control.feedback import require_model
from synth.control.observer import Observer
from synth.control.virtual_constraints import PhaseCurve, VirtualConstraintController
from synth.errors import InvalidInput

__all__ = [
    "PROBE_SHAPES",
    "MID_STEP_SHAPE",
    "YAW_COORDINATE",
    "EventBasis",
    "EventUpdate",
    "shape_coefficients",
]

Array = np.ndarray

#: The default shape terms ``(a, c)`` of ``((1 + s)/2)^a ((1 - s)/2)^c``: the cubic
#: ``((1 + s)/2)^3``, zero with zero slope at the start and 1 at the end of the step.
PROBE_SHAPES: tuple[tuple[int, int], ...] = ((3, 0),)
#: A mid-step term ``((1 + s)/2)^2 (1 - s)/2``: zero with zero slope at the start, zero
#: at the end, largest at s = 1/3.
MID_STEP_SHAPE: tuple[int, int] = (2, 1)
#: Name of the torso yaw coordinate of the 3D models (the heading).
YAW_COORDINATE = "qz"


def shape_coefficients(a: int, c: int, K: int) -> Array:
    """Chebyshev coefficients ``(K,)`` of ``((1 + s)/2)^a ((1 - s)/2)^c`` on ``[-1, 1]``.

    ``(1 + s)/2 = T_0/2 + T_1/2`` and ``(1 - s)/2 = T_0/2 - T_1/2``; products of Chebyshev
    series of such halves have dyadic coefficients, so the polynomial is exact in
    floating point. Zero-padded to ``K`` (at least ``a + c + 1``).

    Raises:
        InvalidInput: ``a < 2`` (no zero slope at the start), ``c < 0``, or ``K`` too
            short for the degree.
    """
    if a < 2 or c < 0:
        raise InvalidInput(
            f"event basis: shape ((1+s)/2)^{a} ((1-s)/2)^{c} needs a >= 2 (zero slope at "
            f"the step's start) and c >= 0"
        )
    if K < a + c + 1:
        raise InvalidInput(
            f"event basis: shape of degree {a + c} needs a phase curve of at least "
            f"{a + c + 1} coefficients, got {K}"
        )
    series = chebyshev.chebmul(chebyshev.chebpow([0.5, 0.5], a), chebyshev.chebpow([0.5, -0.5], c))
    out = np.zeros(K)
    out[: series.size] = series
    return out


@dataclass(frozen=True, eq=False)
class EventBasis:
    """Corrections of each domain's phase curve spanned by ``beta`` (module docstring).

    ``beta`` is ordered shape-major: ``beta[k * n_joints + j]`` multiplies joint
    ``joints[j]`` with shape ``shapes[k]``, so ``m_beta = len(shapes) * len(joints)``.

    Attributes:
        model: The generated model.
        cycle: The domain cycle from its first domain (e.g. ``("R", "L")``, as
            :func:`synth.cycle.domain_cycle`); its odd positions are the mirrored steps
            when the model has a symmetry map.
        joints: Names of the corrected coordinates (``model.coordinates``) in the first
            domain's labelling; default (``None``) the actuated joints, the rows that
            ``model.B`` selects, in the order of ``B``'s columns.
        shapes: ``(a, c)`` of each shape term ``((1 + s)/2)^a ((1 - s)/2)^c``, ``a >= 2``
            (:data:`PROBE_SHAPES` by default; add :data:`MID_STEP_SHAPE` for a mid-step
            term, or raise ``a`` for a later onset).
    """

    model: GeneratedModel
    cycle: tuple[str, ...]
    joints: tuple[str, ...] | None = None
    shapes: tuple[tuple[int, int], ...] = PROBE_SHAPES
    _directions: Mapping[str, Array] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        model = self.model
        cycle = tuple(self.cycle)
        unknown = [d for d in cycle if d not in model.domains]
        if not cycle or unknown or len(set(cycle)) != len(cycle):
            raise InvalidInput(f"{model.name}: event basis cycle {cycle} is not a domain cycle")
        if self.joints is None:
            rows = [np.flatnonzero(model.B[:, i]) for i in range(model.n_u)]
            if any(r.size != 1 for r in rows):
                raise InvalidInput(
                    f"{model.name}: B does not select single joints; name the event basis joints"
                )
            joints = tuple(model.coordinates[int(r[0])] for r in rows)
        else:
            joints = tuple(self.joints)
        missing = [j for j in joints if j not in model.coordinates]
        if not joints or missing or len(set(joints)) != len(joints):
            raise InvalidInput(
                f"{model.name}: event basis joints {joints} must be distinct coordinates "
                f"of {', '.join(model.coordinates)}"
            )
        shapes = tuple((int(a), int(c)) for a, c in self.shapes)
        if not shapes or len(set(shapes)) != len(shapes):
            raise InvalidInput(f"{model.name}: event basis shapes {shapes} must be distinct")
        for a, c in shapes:
            shape_coefficients(a, c, a + c + 1)  # validates a and c
        E = np.zeros((model.n_q, len(joints)))
        for j, name in enumerate(joints):
            E[model.coordinates.index(name), j] = 1.0
        directions = {}
        for k, d in enumerate(cycle):
            Ed = E if k % 2 == 0 or model.symmetry is None else model.symmetry @ E
            Ed.flags.writeable = False
            directions[d] = Ed
        object.__setattr__(self, "cycle", cycle)
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "shapes", shapes)
        object.__setattr__(self, "_directions", MappingProxyType(directions))

    @property
    def size(self) -> int:
        """``m_beta``, the number of parameters."""
        return len(self.shapes) * len(self.joint_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The corrected coordinates (resolved: never ``None``)."""
        assert self.joints is not None
        return self.joints

    def joint_directions(self, domain: str) -> Array:
        """``E_d`` ``(n_q, n_joints)``: unit directions of ``domain``'s corrected joints.

        Mirrored (``S E``) on the alternate domains of a symmetric cycle.
        """
        self._check_domain(domain)
        return self._directions[domain]

    def shape_matrix(self, K: int) -> Array:
        """``(n_shapes, K)`` Chebyshev coefficients of the shape terms."""
        return np.array([shape_coefficients(a, c, K) for a, c in self.shapes])

    def delta(self, domain: str, beta: Any, K: int) -> Array:
        """The correction of ``domain``'s curve coefficients ``(n_q, K)`` for ``beta``."""
        beta = self._check_beta(beta)
        weights = beta.reshape(len(self.shapes), len(self.joint_names)).T  # (n_joints, n_shapes)
        return np.asarray(self.joint_directions(domain) @ weights @ self.shape_matrix(K))

    def directions(self, domain: str, K: int) -> Array:
        """``dC/dbeta`` ``(n_q K, m_beta)`` of ``domain``'s flat curve coefficients C.

        C is column-major (:meth:`~synth.control.virtual_constraints.PhaseCurve.flat`).
        Column ``k n_joints + j`` is ``vec(E_d[:, j] b_k^T) = b_k (x) E_d[:, j]``.
        """
        E, shapes = self.joint_directions(domain), self.shape_matrix(K)
        return np.column_stack([np.kron(b, E[:, j]) for b in shapes for j in range(E.shape[1])])

    def corrected(
        self, controller: VirtualConstraintController, domain: str, beta: Any
    ) -> VirtualConstraintController:
        """``controller`` with ``domain``'s curve replaced by curve + :meth:`delta`.

        The other domains' curves are kept. At ``beta = 0`` it is ``controller`` itself.

        Args:
            controller: The nominal controller (corrections replace, never accumulate:
                pass the same nominal controller at every step).
            domain: The step's domain.
            beta: ``(m_beta,)`` rad.
        """
        require_model(self.model, controller=controller)
        self._check_domain(domain)
        beta = self._check_beta(beta)
        if not np.any(beta):
            return controller
        curve = controller.curves[domain]
        K = curve.coefficients.shape[1]
        new = PhaseCurve(
            curve.tau_start, curve.tau_end, curve.coefficients + self.delta(domain, beta, K)
        )
        return controller.with_parameters(curves={**controller.curves, domain: new})

    def to_dict(self) -> dict[str, Any]:
        """``{"cycle": [...], "joints": [...], "shapes": [[a, c], ...]}`` (plain lists)."""
        return {
            "cycle": list(self.cycle),
            "joints": list(self.joint_names),
            "shapes": [list(s) for s in self.shapes],
        }

    @classmethod
    def from_dict(cls, model: GeneratedModel, record: Any) -> EventBasis:
        """The basis of :meth:`to_dict`'s ``record`` on ``model``.

        Raises:
            InvalidInput: A key is missing or malformed (one line).
        """
        record = _record(model, record, "event basis", ("cycle", "joints", "shapes"))
        try:
            cycle = tuple(str(d) for d in record["cycle"])
            joints = tuple(str(j) for j in record["joints"])
            shapes = tuple((int(a), int(c)) for a, c in record["shapes"])
        except (TypeError, ValueError):
            raise InvalidInput(
                f"{model.name}: event basis record: cycle and joints must be lists of names, "
                f"shapes a list of [a, c] pairs"
            ) from None
        return cls(model, cycle, joints, shapes)

    def _check_domain(self, domain: str) -> None:
        if domain not in self._directions:
            raise InvalidInput(
                f"{self.model.name}: domain {domain!r} is not in the event basis cycle {self.cycle}"
            )

    def _check_beta(self, beta: Any) -> Array:
        b = np.asarray(beta, dtype=float)
        if b.shape != (self.size,) or not np.all(np.isfinite(b)):
            raise InvalidInput(
                f"{self.model.name}: beta must be {self.size} finite numbers, got shape {b.shape}"
            )
        return b


def _record(
    model: GeneratedModel, record: Any, what: str, keys: tuple[str, ...]
) -> Mapping[str, Any]:
    """``record`` if it is a mapping with exactly ``keys``; InvalidInput naming ``what``."""
    if not isinstance(record, Mapping):
        raise InvalidInput(f"{model.name}: {what} record must be a mapping")
    if set(record) != set(keys):
        raise InvalidInput(f"{model.name}: {what} record keys {sorted(record)} != {sorted(keys)}")
    return record


def _frozen(a: Any, shape: tuple[int, ...], what: str, model: GeneratedModel) -> Array:
    """A read-only float copy of ``a`` with ``shape``; InvalidInput naming ``what`` else."""
    try:
        out = np.array(a, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInput(f"{model.name}: {what} must be numbers") from None
    if out.shape != shape or not np.all(np.isfinite(out)):
        raise InvalidInput(
            f"{model.name}: {what} must be finite with shape {shape}, got {out.shape}"
        )
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class EventUpdate:
    """The event-based law ``beta = c K_d (x - x*_d)`` (module docstring), a value.

    Attributes:
        basis: The corrections ``beta`` spans.
        gains: ``K_d`` ``(m_beta, n_x)`` of each domain of the cycle (rad per state unit).
        starts: ``x*_d`` ``(n_x,)``, the orbit's post-impact state of each domain (in
            that domain's coordinates).
        beta_max: Bound on every ``|beta_i|`` (rad, > 0).
        modulo_yaw: Ignore the heading: the gains' yaw column counts as zero, so the
            update does not react to a change of heading (an orbit is then stabilized
            modulo yaw).
        yaw_coordinate: Name of the yaw coordinate (used with ``modulo_yaw``).
        region: ``P_d`` ``(n_x, n_x)`` of each domain, symmetric positive semidefinite:
            the region ``{dx^T P_d dx <= 1}`` of the unscaled law (module docstring);
            ``None``: the peak bound only.
    """

    basis: EventBasis
    gains: Mapping[str, Array]
    starts: Mapping[str, Array]
    beta_max: float
    modulo_yaw: bool = False
    yaw_coordinate: str = YAW_COORDINATE
    region: Mapping[str, Array] | None = None

    def __post_init__(self) -> None:
        model, cycle = self.basis.model, self.basis.cycle
        if set(self.gains) != set(cycle) or set(self.starts) != set(cycle):
            raise InvalidInput(
                f"{model.name}: event update needs gains and starts for the domains {cycle}, "
                f"got {sorted(self.gains)} and {sorted(self.starts)}"
            )
        m, n = self.basis.size, model.n_x
        gains = {d: _frozen(self.gains[d], (m, n), f"event gain K[{d!r}]", model) for d in cycle}
        starts = {d: _frozen(self.starts[d], (n,), f"event start x*[{d!r}]", model) for d in cycle}
        beta_max = float(self.beta_max)
        if not (beta_max > 0 and math.isfinite(beta_max)):
            raise InvalidInput(f"{model.name}: beta_max must be a positive number, got {beta_max}")
        if self.modulo_yaw and self.yaw_coordinate not in model.coordinates:
            raise InvalidInput(
                f"{model.name}: no yaw coordinate {self.yaw_coordinate!r} "
                f"(coordinates {', '.join(model.coordinates)})"
            )
        if self.region is not None:
            if set(self.region) != set(cycle):
                raise InvalidInput(
                    f"{model.name}: event update region needs the domains {cycle}, "
                    f"got {sorted(self.region)}"
                )
            region = {}
            for d in cycle:
                P = _frozen(self.region[d], (n, n), f"event region P[{d!r}]", model)
                if not np.allclose(P, P.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(P).max())):
                    raise InvalidInput(f"{model.name}: event region P[{d!r}] is not symmetric")
                region[d] = P
            object.__setattr__(self, "region", MappingProxyType(region))
        object.__setattr__(self, "gains", MappingProxyType(gains))
        object.__setattr__(self, "starts", MappingProxyType(starts))
        object.__setattr__(self, "beta_max", beta_max)
        object.__setattr__(self, "modulo_yaw", bool(self.modulo_yaw))

    @property
    def model(self) -> GeneratedModel:
        """The model of the basis."""
        return self.basis.model

    def gain(self, domain: str) -> Array:
        """The gain applied in ``domain`` ``(m_beta, n_x)``.

        ``K_d``, with its yaw column zero when ``modulo_yaw``.
        """
        if domain not in self.gains:
            raise InvalidInput(
                f"{self.model.name}: domain {domain!r} is not in the event update's cycle "
                f"{self.basis.cycle}"
            )
        K = self.gains[domain]
        if not self.modulo_yaw:
            return K
        K = K.copy()
        K[:, self.model.coordinates.index(self.yaw_coordinate)] = 0.0
        return K

    def beta(self, domain: str, x_start: Any) -> Array:
        """``beta = c K_d (x - x*_d)`` ``(m_beta,)`` rad, ``|beta_i| <= beta_max``.

        Args:
            domain: The step's domain.
            x_start: The post-impact state (or its estimate) ``(n_x,)`` of ``domain``.
        """
        x = np.asarray(x_start, dtype=float)
        if x.shape != (self.model.n_x,) or not np.all(np.isfinite(x)):
            raise InvalidInput(
                f"{self.model.name}: the step's start state must be {self.model.n_x} finite "
                f"numbers, got shape {x.shape}"
            )
        dx = x - self.starts[domain]
        raw = self.gain(domain) @ dx
        if self.region is not None:
            level = float(dx @ self.region[domain] @ dx)
            if level > 1.0:  # outside the certified region: its boundary's correction
                raw = raw / math.sqrt(level)
        peak = float(np.max(np.abs(raw))) if raw.size else 0.0
        return raw if peak <= self.beta_max else raw * (self.beta_max / peak)

    def controller_for(
        self, controller: VirtualConstraintController, domain: str, x_start: Any
    ) -> tuple[VirtualConstraintController, Array]:
        """The controller of the step that starts at ``x_start`` in ``domain``, and its beta.

        Args:
            controller: The nominal controller (the orbit's curves).
            domain: The step's domain.
            x_start: Its post-impact state ``(n_x,)``.

        Returns:
            ``(controller with domain's curve corrected, beta)``; at ``beta = 0`` the
            nominal controller itself.
        """
        beta = self.beta(domain, x_start)
        return self.basis.corrected(controller, domain, beta), beta

    def observer_for(
        self, observer: Observer, domain: str, x_hat_start: Any
    ) -> tuple[Observer, Array]:
        """The observer of the step, its controller corrected from the estimate.

        The observer integrates the estimate with its own controller, which also drives
        the plant (``Gamma(x_hat)``), so both use the same corrected curve.

        Args:
            observer: The nominal observer.
            domain: The step's domain.
            x_hat_start: The estimate after the impact reset ``(n_x,)``.

        Returns:
            ``(observer with the corrected controller, beta)``; at ``beta = 0`` the
            nominal observer itself.
        """
        controller, beta = self.controller_for(observer.controller, domain, x_hat_start)
        if controller is observer.controller:
            return observer, beta
        return observer.with_controller(controller), beta

    def for_step(self, feedback: Any, domain: str, state: Any) -> tuple[Any, Array]:
        """The feedback of the step that starts at ``state`` in ``domain``, and its beta.

        Args:
            feedback: The nominal ``VirtualConstraintController`` (``beta`` from the
                post-impact state ``state`` ``(n_x,)``) or ``Observer`` (``beta`` from
                the estimate, the second half of ``state`` ``(2 n_x,)``: output feedback).
            domain: The step's domain.
            state: The simulator's state at the step's start.

        Returns:
            ``(corrected feedback, beta)``, as :meth:`controller_for` / :meth:`observer_for`.
        """
        x = np.asarray(state, dtype=float)
        if isinstance(feedback, Observer):
            return self.observer_for(feedback, domain, x[self.model.n_x :])
        if isinstance(feedback, VirtualConstraintController):
            return self.controller_for(feedback, domain, x)
        raise InvalidInput(
            f"{self.model.name}: an event update corrects a VirtualConstraintController or "
            f"an Observer, not {type(feedback).__name__}"
        )

    def to_dict(self) -> dict[str, Any]:
        """The update as plain lists and numbers (JSON), read by :meth:`from_dict`.

        Keys: ``basis`` (:meth:`EventBasis.to_dict`), ``gains`` ``{domain: K_d as m_beta
        rows of n_x}``, ``starts`` ``{domain: x*_d (n_x)}``, ``beta_max`` (rad),
        ``modulo_yaw`` (bool), ``yaw_coordinate`` (str), ``region`` (``{domain: P_d as
        n_x rows of n_x}`` or ``null``).
        """
        cycle = self.basis.cycle
        region = self.region
        return {
            "basis": self.basis.to_dict(),
            "gains": {d: self.gains[d].tolist() for d in cycle},
            "starts": {d: self.starts[d].tolist() for d in cycle},
            "beta_max": self.beta_max,
            "modulo_yaw": self.modulo_yaw,
            "yaw_coordinate": self.yaw_coordinate,
            "region": None if region is None else {d: region[d].tolist() for d in cycle},
        }

    @classmethod
    def from_dict(cls, model: GeneratedModel, record: Any) -> EventUpdate:
        """The update of :meth:`to_dict`'s ``record`` on ``model`` (floats kept exactly).

        Raises:
            InvalidInput: A key is missing or malformed (one line).
        """
        keys = ("basis", "gains", "starts", "beta_max", "modulo_yaw", "yaw_coordinate", "region")
        record = _record(model, record, "event update", keys)
        basis = EventBasis.from_dict(model, record["basis"])
        gains, starts, region = record["gains"], record["starts"], record["region"]
        if not isinstance(gains, Mapping) or not isinstance(starts, Mapping):
            raise InvalidInput(f"{model.name}: event update gains and starts must be mappings")
        if region is not None and not isinstance(region, Mapping):
            raise InvalidInput(f"{model.name}: event update region must be a mapping or null")
        if not isinstance(record["modulo_yaw"], bool):
            raise InvalidInput(f"{model.name}: event update modulo_yaw must be true or false")
        try:
            beta_max = float(record["beta_max"])
        except (TypeError, ValueError):
            raise InvalidInput(f"{model.name}: event update beta_max must be a number") from None
        return cls(
            basis, dict(gains), dict(starts), beta_max, record["modulo_yaw"],
            str(record["yaw_coordinate"]), None if region is None else dict(region),
        )  # fmt: skip
