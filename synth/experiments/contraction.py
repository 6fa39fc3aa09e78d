"""Stride contraction: the state feedback's deviation from the orbit, stride by stride.

A nonlinear check of a designed controller beside its linear certificate: from a start
``offset`` off the orbit, the deviation in section coordinates after each stride (one
step per domain of the cycle). Near the orbit consecutive deviations shrink by the
spectral radius of ``A11``; far from it, or where ``A11`` has large transients, the walk
may grow or fall (the failure is reported, not raised).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import VirtualConstraintController
from synth.cycle import Section, domain_cycle
from synth.errors import HybridSimulationError
from synth.sim.hybrid import simulate

__all__ = ["stride_contraction"]

FloatArray = np.ndarray


def stride_contraction(
    model: GeneratedModel,
    controller: VirtualConstraintController,
    domain: str,
    x0: FloatArray,
    strides: int = 30,
    offset: float = 1e-3,
    seed: int = 0,
    exclude: tuple[int, ...] = (),
) -> dict[str, Any]:
    """State feedback from ``offset`` off the orbit: per-stride contraction ratios.

    ``exclude``: section coordinates left out of the deviation (the yaw, for stability
    modulo yaw: the heading settles to a new constant and is not a deviation).

    The start is ``x0`` moved by ``offset`` (max norm) along a seeded random direction of
    the post-impact section (:class:`synth.cycle.Section`). Each stride
    (one step per domain of the cycle) the deviation from ``x0`` in section coordinates
    is measured; the ratio of consecutive deviations tends to the spectral radius of
    A11 when the dominant eigenvalue is real and simple.

    Returns:
        ``{"offset", "excluded", "deviations", "ratios", "mean_late_ratio",
        "strides_completed", "failure"}`` (plain values): ``deviations`` per stride start
        (max norm), ``ratios`` of consecutive ones, ``mean_late_ratio`` their geometric
        mean over the later half, ``failure`` the simulation error's line or ``""``.
    """
    section = Section.at(model, domain, x0)
    z0 = section.coords(x0)
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=z0.shape)
    z = z0 + offset * direction / np.max(np.abs(direction))
    x = section.state(z)
    steps = len(domain_cycle(model, domain))
    keep = np.array([i for i in range(z0.size) if i not in exclude], dtype=int)

    def deviation(state: FloatArray) -> float:
        return float(np.max(np.abs((section.coords(state) - z0)[keep])))

    deviations = [deviation(x)]
    failure = ""
    current = domain
    for _ in range(strides):
        try:
            sim = simulate(model, controller, current, x, steps=steps)
        except HybridSimulationError as exc:
            failure = " ".join(str(exc).split())
            break
        x, current = sim.x, sim.domain
        deviations.append(deviation(x))
    ratios = [b / a for a, b in zip(deviations[:-1], deviations[1:], strict=True) if a > 0]
    late = [r for r in ratios[len(ratios) // 2 :] if r > 0]
    return {
        "offset": offset,
        "excluded": list(exclude),
        "deviations": deviations,
        "ratios": ratios,
        # the dominant pair may be complex: the geometric mean of the later ratios is
        # what tends to rho
        "mean_late_ratio": float(np.exp(np.mean(np.log(late)))) if late else float("nan"),
        "strides_completed": len(deviations) - 1,
        "failure": failure,
    }
