"""External pushes: a force on a body point (or the centre of mass) over a time window.

A force F (N, world axes) at a point p(q) adds the generalized force J_p(q)^T F to the
pinned dynamics, M ddq + h = B u + J_p^T F, with J_p the Jacobian of p relative to the
stance foot. The paper pushes with 70 N horizontally in the frontal plane (world x) at
the centre of mass for 20 % of step 5 (sec. 6.4). The force switches on and off
discontinuously: :func:`synth.sim.hybrid.simulate` (``disturbances=``) stops and restarts
the integration at every switch (:func:`switch_times`), on both routes, so no step
straddles one. The stance-foot contact checks include the push: the accelerations carry
it, and the ground reaction (Newton's law for the whole robot) excludes its force.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from modelgen.runtime import GeneratedModel
from synth.errors import InvalidInput

__all__ = [
    "Disturbance",
    "check_point",
    "point_jacobian",
    "push_points",
    "push_forces",
    "push_acceleration",
    "switch_times",
]


@dataclass(frozen=True)
class Disturbance:
    """A constant force applied on ``[t_start, t_end)`` (s).

    Attributes:
        force: ``(3,)`` force in world axes (N).
        t_start: Switch-on time (s, simulation clock).
        t_end: Switch-off time (s).
        point: ``"com"`` or the name of a point of the model.
    """

    force: tuple[float, float, float]
    t_start: float
    t_end: float
    point: str = "com"

    def active(self, t: float) -> bool:
        """Whether the force acts at time ``t``."""
        return self.t_start <= t < self.t_end


#: Point Jacobians by (model content hash, domain, point): the hash names the model's
#: equations, so two loaded copies of one model share them and no stale entry survives.
_JACOBIANS: dict[tuple[str, str, str], ca.Function] = {}


def check_point(model: GeneratedModel, point: str) -> None:
    """Raise :class:`~synth.errors.InvalidInput` unless ``point`` is ``"com"`` or a point."""
    if point != "com" and point not in model.points_names:
        raise InvalidInput(
            f"{model.name}: unknown disturbance point {point!r} "
            f"(have com, {', '.join(model.points_names)})"
        )


def point_jacobian(model: GeneratedModel, domain: str, point: str) -> ca.Function:
    """CasADi ``q -> J (3, n_q)`` of a point (or ``"com"``) relative to the stance foot."""
    key = (model.meta["hash"], domain, point)
    if key not in _JACOBIANS:
        check_point(model, point)
        q = ca.SX.sym("q", model.n_q)
        if point == "com":
            p = model.casadi[f"com_{domain}"](q, ca.SX.zeros(model.n_q))[0]
        else:
            p = model.casadi[f"points_{domain}"](q)[model.points_names.index(point)]
        _JACOBIANS[key] = ca.Function(f"J_{point}_{domain}", [q], [ca.jacobian(p, q)])
    return _JACOBIANS[key]


def push_points(disturbances: Sequence[Disturbance]) -> tuple[str, ...]:
    """The distinct points pushed by ``disturbances``, sorted (the compiled loops' key)."""
    return tuple(sorted({d.point for d in disturbances}))


def push_forces(disturbances: Sequence[Disturbance], points: Sequence[str], t: float) -> np.ndarray:
    """Total force on each of ``points`` at time ``t`` (s): ``(len(points) * 3,)`` N."""
    out = np.zeros((len(points), 3))
    for d in disturbances:
        if d.active(t):
            out[list(points).index(d.point)] += np.asarray(d.force, dtype=float)
    return out.ravel()


def switch_times(disturbances: Sequence[Disturbance]) -> np.ndarray:
    """Sorted times (s) at which some force switches on or off."""
    return np.unique([t for d in disturbances for t in (d.t_start, d.t_end)])


def push_acceleration(
    model: GeneratedModel, domain: str, q: np.ndarray, points: Sequence[str], forces: np.ndarray
) -> np.ndarray:
    """``M^-1 sum_i J_i^T F_i`` ``(n_q,)`` (rad/s^2) of forces ``(3 k,)`` N on ``points``."""
    tau = np.zeros(model.n_q)
    for i, point in enumerate(points):
        F = forces[3 * i : 3 * i + 3]
        if np.any(F):
            tau += np.asarray(point_jacobian(model, domain, point)(q)).T @ F
    return np.linalg.solve(model.M(domain, q), tau)
