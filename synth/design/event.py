r"""The stride-level layer: event-based updates of the virtual constraints, designed.

Beyond the paper's continuous family (fixed ``q*(tau)``, ``H`` and the output gains), the
layer corrects each step's phase curve once, at the step's start, from the state at the
impact (or its estimate): ``beta_d = c K_d (x - x*_d)``
(:class:`~synth.control.event.EventUpdate`). On the orbit ``beta = 0``, so the orbit and
the continuous design are unchanged; off it the step-to-step map becomes

    delta x_{d+1} = (A_d + B_d K_d) delta x_d,    B_d = dP_d / dbeta,

per step ``d`` of the cycle (:func:`synth.analysis.event_jacobian.event_jacobian`: the
variational equations' parameter columns). The gains come from the periodic LMI of
:mod:`synth.synthesis.periodic`: ``W_d``, ``Y_d = K_d W_d`` with
``[[r^2 W_d, (A_d W_d + B_d Y_d)^T], [., W_{d+1}]] >= 0`` and ``I <= W_d <= kappa I``
certify the rate ``r`` per step (``r^N`` per stride) and ``max_k ||Phi|| <= sqrt(kappa)
r^k``. By default the rate is the least certified one at ``kappa``, raised by
``rate_margin``, with the least transient constant at that rate: a deadbeat update is
the fastest and the most fragile, so a moderate rate leaves room for ``kappa`` to fall.

**The region.** ``V_d(x) = x^T W_d^-1 x`` falls every step, so the ellipsoids
``{V_d <= level}`` are invariant. On them ``|beta_i| <= sqrt(level k_i W_d k_i^T)``,
so with ``level = beta_max^2 / max_{d,i} k_i W_d k_i^T`` the linear law never exceeds
``beta_max`` there: every state within ``radius = sqrt(level)`` of the orbit (``W_d >= I``)
converges at the certified rate with ``c = 1``. With ``options.region`` (the default)
the LMI makes that region as large as it can under the cap ``kappa`` (the
saturation-avoidance LMI, :func:`~synth.synthesis.periodic.periodic_lmi` with
``beta_max``), and the update scales ``beta`` into it: outside the ellipsoid the state
is projected onto its boundary, keeping ``beta``'s direction
(:class:`~synth.control.event.EventUpdate`'s ``region``). A large perturbation then gets
no more correction than the certificate covers, and the continuous design, which
survives it alone, carries the state back. The update is never switched off: removing
the correction is a larger change of the feedback than shortening it. Without
``options.region`` the LMI minimises cond W and only the peak bound ``beta_max`` scales.

**Full state or modulo yaw.** Proposition 1 makes the continuous loop neutral to the
heading (the stride map's yaw eigenvalue is 1). With the yaw column of ``K`` free, the
layer also steers the heading back: full-state stability. ``modulo_yaw`` leaves the
heading alone (the LMI on the subspace without the yaw coordinate).

The stored record (:class:`EventDesign`) keeps ``A_d``, ``B_d``, ``K_d`` and ``W_d``, so the
certificate can be rechecked without recomputing the Jacobian
(:func:`synth.synthesis.periodic.check_periodic`).

Units: rad (``beta``, ``beta_max``), rad and rad/s (states); the matrices mix them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.event import YAW_COORDINATE, EventBasis, EventUpdate
from synth.control.virtual_constraints import VirtualConstraintController
from synth.cycle import domain_cycle
from synth.design.options import EventOptions
from synth.errors import InvalidInput
from synth.gaits.orbit import ClosedLoopOrbit
from synth.persistence import record_hash
from synth.spectra import spectral_radius

__all__ = ["EventDesign", "design_event_layer", "controller_hash", "stride_map"]

Array = np.ndarray


def controller_hash(controller: VirtualConstraintController) -> str:
    """SHA-256 of the controller's output matrices and gains: what the layer was made on."""
    return record_hash(
        {
            "xi": {d: v.tolist() for d, v in sorted(controller.xi.items())},
            "gains": controller.gains.tolist(),
        }
    )


def stride_map(A: tuple[Array, ...], B: tuple[Array, ...], K: tuple[Array, ...]) -> Array:
    """The closed-loop stride map ``prod_d (A_d + B_d K_d)`` (later steps on the left)."""
    M = np.eye(A[0].shape[1])
    for a, b, k in zip(A, B, K, strict=True):
        M = (a + b @ k) @ M
    return M


def _region_shape(W: Array, V: Array | None, radius: float) -> Array:
    """``P_d = V W_d^-1 V^T / radius^2``: the certified ellipsoid ``{dx^T P_d dx <= 1}``.

    ``W_d`` lives in the stabilized coordinates ``V^T dx`` (``V = I`` without a basis);
    ``radius`` (state units) is the level's square root (:func:`_radius`). Symmetrized
    against round-off.
    """
    P = np.linalg.inv(W) / radius**2
    if V is not None:
        P = V @ P @ V.T
    return 0.5 * (P + P.T)


def _radius(K: tuple[Array, ...], W: tuple[Array, ...], V: tuple[Array, ...] | None) -> float:
    """``sqrt(level)`` of the region where the linear law keeps ``|beta_i| <= 1`` (per rad).

    ``W_d`` lives in the stabilized coordinates (``V_d^T x``); the gain there is
    ``K_d V_d``. Scale by ``beta_max`` for the radius in state units.
    """
    sigma = 0.0
    for d, (k, w) in enumerate(zip(K, W, strict=True)):
        kr = k if V is None else k @ V[d]
        sigma = max(sigma, float(np.max(np.einsum("ij,jk,ik->i", kr, w, kr), initial=0.0)))
    return math.inf if sigma == 0.0 else 1.0 / math.sqrt(sigma)


@dataclass(frozen=True, eq=False)
class EventDesign:
    """A designed stride-level layer and its certificate.

    Attributes:
        update: The law (basis, gains ``K_d``, orbit starts ``x*_d``, ``beta_max``).
        A: ``A_d`` ``(n_x, n_x)`` per step of the cycle, at the orbit.
        B: ``B_d = dP_d/dbeta`` ``(n_x, m_beta)`` per step.
        W: The certificate's ``W_d`` (in the stabilized coordinates: ``n_x`` full state,
            ``n_x - 1`` modulo yaw), normalised to ``min_d lambda_min(W_d) = 1``.
        rate: Certified rate per step ``r``.
        kappa: The cap ``I <= W_d <= kappa I`` the certificate was solved under.
        w_condition: ``max lambda_max(W) / min lambda_min(W)``, the certificate's own
            transient constant (``max ||Phi|| <= sqrt(w_condition) r^k``).
        radius: Radius (state units) of the ball about the orbit inside the invariant
            region where the linear law keeps ``|beta_i| <= beta_max``.
        spectral_radius: rho of the closed-loop stride map, full state (or modulo yaw).
        transient_bound: ``max_k ||M^k||_2`` of the stride map ``M``, computed directly.
        seconds: Wall time of the Jacobian and of the LMI design, s.
        orbit_hash: The orbit the layer was designed on.
        controller_hash: :func:`controller_hash` of the continuous controller it rides on.
    """

    update: EventUpdate
    A: tuple[Array, ...]
    B: tuple[Array, ...]
    W: tuple[Array, ...]
    rate: float
    kappa: float
    w_condition: float
    radius: float
    spectral_radius: float
    transient_bound: float
    seconds: Mapping[str, float]
    orbit_hash: str
    controller_hash: str

    @property
    def modulo_yaw(self) -> bool:
        """Whether the layer stabilizes the orbit modulo yaw only."""
        return self.update.modulo_yaw

    @property
    def certified_rate(self) -> float:
        """Certified rate per stride, ``r^N``."""
        return float(self.rate ** len(self.A))

    @property
    def spectral_radius_per_step(self) -> float:
        """``spectral_radius^(1/N)``: the per-step figure of a symmetric gait."""
        return float(self.spectral_radius ** (1.0 / len(self.A)))

    def basis_vectors(self) -> tuple[Array, ...] | None:
        """``V_d`` of the stabilized subspace (``None``: full state)."""
        if not self.modulo_yaw:
            return None
        model = self.update.model
        keep = [i for i in range(model.n_x) if i != model.coordinates.index(YAW_COORDINATE)]
        V = np.eye(model.n_x)[:, keep]
        return tuple(V for _ in self.A)

    def summary(self) -> dict[str, Any]:
        """The ``"event"`` object of ``synth design --json`` (plain values)."""
        return {
            "spectral_radius": self.spectral_radius,
            "spectral_radius_per_step": self.spectral_radius_per_step,
            "certified_rate": self.certified_rate,
            "kappa": self.w_condition,
            "transient_bound": self.transient_bound,
            "modulo_yaw": self.modulo_yaw,
            "beta_max": self.update.beta_max,
            "radius": self.radius,
            "seconds": float(sum(self.seconds.values())),
        }

    def to_json(self) -> dict[str, Any]:
        """Plain JSON (inverse of :meth:`from_json`)."""
        return {
            "update": self.update.to_dict(),
            "A": [a.tolist() for a in self.A],
            "B": [b.tolist() for b in self.B],
            "W": [w.tolist() for w in self.W],
            "rate": self.rate,
            "kappa": self.kappa,
            "w_condition": self.w_condition,
            "radius": self.radius,
            "spectral_radius": self.spectral_radius,
            "transient_bound": self.transient_bound,
            "seconds": dict(self.seconds),
            "orbit_hash": self.orbit_hash,
            "controller_hash": self.controller_hash,
        }

    @classmethod
    def from_json(cls, model: GeneratedModel, record: Any) -> EventDesign:
        """Rebuild from :meth:`to_json`'s dictionary.

        Raises:
            InvalidInput: A key is missing or malformed (one line naming it).
        """
        keys = {f for f in cls.__dataclass_fields__}
        if not isinstance(record, Mapping) or set(record) != keys:
            got = sorted(record) if isinstance(record, Mapping) else type(record).__name__
            raise InvalidInput(
                f"{model.name}: event design must have keys {sorted(keys)}, got {got}"
            )
        try:
            A, B, W = (
                tuple(np.asarray(m, dtype=float) for m in record[k]) for k in ("A", "B", "W")
            )
            rate, kappa, w_condition, radius, rho, bound = (
                float(record[k])
                for k in (
                    "rate", "kappa", "w_condition", "radius", "spectral_radius",
                    "transient_bound",
                )
            )  # fmt: skip
            seconds = {str(k): float(v) for k, v in dict(record["seconds"]).items()}
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"{model.name}: event design: malformed number: {exc}") from None
        return cls(
            update=EventUpdate.from_dict(model, record["update"]),
            A=A,
            B=B,
            W=W,
            rate=rate,
            kappa=kappa,
            w_condition=w_condition,
            radius=radius,
            spectral_radius=rho,
            transient_bound=bound,
            seconds=seconds,
            orbit_hash=str(record["orbit_hash"]),
            controller_hash=str(record["controller_hash"]),
        )


def design_event_layer(
    orbit: ClosedLoopOrbit,
    controller: VirtualConstraintController,
    options: EventOptions | None = None,
    *,
    orbit_hash: str = "",
) -> EventDesign:
    """Design the stride-level layer on ``orbit`` for the continuous ``controller``.

    Args:
        orbit: The exact closed-loop orbit (its curves are the layer's nominal curves).
        controller: The continuous controller the layer rides on (its ``xi`` and gains).
        options: The layer's settings (default :class:`EventOptions`).
        orbit_hash: The orbit's hash recorded as lineage.

    Returns:
        The :class:`EventDesign`, its certificate rechecked in numpy by the engine.

    Raises:
        BMIInfeasible: No certificate within the cap (one line).
        InvalidInput: Bad options (one line).
    """
    from synth.analysis.event_jacobian import event_jacobian
    from synth.synthesis.bmi import transient_bound
    from synth.synthesis.periodic import periodic_lmi, smallest_rate

    opts = options or EventOptions()
    model = orbit.model
    cycle = tuple(domain_cycle(model, orbit.domain))
    joints = None if opts.joints is None else tuple(opts.joints)
    basis = EventBasis(model, cycle, joints=joints, shapes=tuple(opts.shapes))
    if opts.modulo_yaw and YAW_COORDINATE not in model.coordinates:
        raise InvalidInput(f"{model.name}: no yaw coordinate {YAW_COORDINATE!r}: modulo_yaw")
    t0 = time.perf_counter()
    jac = event_jacobian(model, controller, orbit.domain, orbit.x0, basis)
    t1 = time.perf_counter()
    A, B = tuple(jac.A), tuple(jac.B)
    V = None
    if opts.modulo_yaw:
        keep = [i for i in range(model.n_x) if i != model.coordinates.index(YAW_COORDINATE)]
        V = [np.eye(model.n_x)[:, keep] for _ in A]
    rate = opts.rate
    if rate is None:
        least = smallest_rate(A, B, kappa=opts.kappa, basis=V, rate_atol=opts.rate_atol)
        rate = min(1.0, least.rate * opts.rate_margin)
    beta_max = opts.beta_max if opts.region else None
    lmi = periodic_lmi(A, B, rate, kappa=opts.kappa, beta_max=beta_max, basis=V)
    t2 = time.perf_counter()
    K = tuple(np.asarray(k, dtype=float) for k in lmi.K)
    W = tuple(np.asarray(w, dtype=float) for w in lmi.W)
    radius = opts.beta_max * _radius(K, W, None if V is None else tuple(V))
    starts = dict(zip(cycle, (np.asarray(s, dtype=float) for s in jac.starts), strict=True))
    region = None
    if opts.region:
        region = {d: _region_shape(w, None if V is None else V[i], radius)
                  for i, (d, w) in enumerate(zip(cycle, W, strict=True))}  # fmt: skip
    update = EventUpdate(
        basis, dict(zip(cycle, K, strict=True)), starts, opts.beta_max, opts.modulo_yaw,
        region=region,
    )  # fmt: skip
    M = stride_map(A, B, K)
    if opts.modulo_yaw:
        yaw = model.coordinates.index(YAW_COORDINATE)
        M = np.delete(np.delete(M, yaw, axis=0), yaw, axis=1)
    return EventDesign(
        update=update,
        A=A,
        B=B,
        W=W,
        rate=float(lmi.rate),
        kappa=float(opts.kappa),
        w_condition=float(lmi.W_condition),
        radius=radius,
        spectral_radius=float(spectral_radius(M)),
        transient_bound=float(transient_bound(M)[0]),
        seconds={"jacobian": t1 - t0, "lmi": t2 - t1},
        orbit_hash=orbit_hash,
        controller_hash=controller_hash(controller),
    )
