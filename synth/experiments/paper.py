"""The paper's sec. 6 experiments on the walk engine: velocity error, push, yaw.

Each experiment is one or two :func:`~synth.experiments.walks.walk` calls from the
orbit's start with the paper's initial estimate, plus the metrics that experiment
reports (the per-step metrics every walk carries are defined in
:mod:`synth.experiments.walks`):

* :func:`velocity_error_walk` (fig. 2, and figs. 4-5 with other measurements): the
  plant starts on the orbit, every velocity estimate off by ``velocity_error``
  (the paper: +0.9); how much the distance to the orbit and the estimation error shrink.
* :func:`push_walk` (fig. 3): the same walk plus a :class:`~synth.experiments.walks.Push`
  during one step; the largest deviation after it and the steps to recover below
  :data:`RECOVERY_DISTANCE`.
* :func:`compare_yaw_measurements` (figs. 4-5): the same walk with and without the IMU
  yaw angles; the settled yaw estimation error and heading of each
  (:class:`YawComparison`).

Each takes an optional ``update``: the stride-level layer's event-based corrections
(:class:`~synth.control.event.EventUpdate`), from the estimate at each step's start.

Units: s, m, rad, rad/s, N.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.event import EventUpdate
from synth.control.observer import PAPER_VELOCITY_ERROR, Observer, velocity_error_start
from synth.errors import InvalidInput
from synth.experiments.walks import Push, WalkResult, WalkSettings, walk
from synth.gaits.orbit import ClosedLoopOrbit
from synth.persistence import finite_or_none

__all__ = [
    "PAPER_STEPS",
    "RECOVERY_DISTANCE",
    "SETTLE_STEPS",
    "YawComparison",
    "compare_yaw_measurements",
    "push_walk",
    "velocity_error_walk",
]

Array = np.ndarray

#: Steps of the paper's walks (sec. 6.4, figs. 2-5).
PAPER_STEPS = 100
#: A walk has recovered from a push once the distance to the orbit at every later step
#: start stays below this (rad, rad/s, Euclidean over the state; modulo yaw when the walk
#: measures modulo yaw): about 1 deg and 1 deg/s per coordinate, far below the push's
#: deviation and far above the integration error (~1e-6 at WalkSettings' tolerances).
RECOVERY_DISTANCE = 0.02
#: Values "settled" are summarized over this many last steps (fig. 4-5: value, spread).
SETTLE_STEPS = 10


def velocity_error_walk(
    model: GeneratedModel,
    observer: Observer,
    orbit: ClosedLoopOrbit,
    *,
    steps: int = PAPER_STEPS,
    velocity_error: float = PAPER_VELOCITY_ERROR,
    name: str = "velocity_error",
    settings: WalkSettings | None = None,
    update: EventUpdate | None = None,
) -> WalkResult:
    """Fig. 2 (and 4-5 with other measurements): velocity estimates off, plant on the orbit.

    Every velocity estimate is off by ``velocity_error``: ``dq_hat = (1 + velocity_error)
    dq`` (:func:`~synth.control.observer.velocity_error_start`; the paper: +0.9).

    Own metrics: ``initial_estimation_error``, ``distance_reduction`` and
    ``estimation_error_reduction`` (final / largest value over the walk).
    """
    x0 = np.array(orbit.x0, dtype=float)
    x_hat0 = velocity_error_start(x0, velocity_error)
    res = walk(
        model, observer, orbit, x0, x_hat0, steps=steps, name=name, settings=settings,
        update=update,
    )  # fmt: skip
    d, e = res.distances(), res.estimation_errors()
    metrics = {
        "velocity_error": velocity_error,
        "initial_estimation_error": finite_or_none(float(e[0])),
        "peak_distance": finite_or_none(float(np.max(d))),
        "distance_reduction": finite_or_none(float(d[-1] / np.max(d))) if np.max(d) > 0 else None,
        "estimation_error_reduction": finite_or_none(float(e[-1] / e[0])) if e[0] > 0 else None,
    }
    return _with_metrics(res, metrics)


def _with_metrics(res: WalkResult, metrics: Mapping[str, Any]) -> WalkResult:
    return replace(res, metrics={**res.metrics, **metrics})


def push_walk(
    model: GeneratedModel,
    observer: Observer,
    orbit: ClosedLoopOrbit,
    *,
    steps: int = PAPER_STEPS,
    velocity_error: float = PAPER_VELOCITY_ERROR,
    push: Push | None = None,
    recovery_distance: float = RECOVERY_DISTANCE,
    name: str = "push",
    settings: WalkSettings | None = None,
    update: EventUpdate | None = None,
) -> WalkResult:
    """Fig. 3: the velocity-error walk plus a push during one step (default the paper's).

    Own metrics: ``peak_deviation`` (largest distance to the orbit at the step starts
    after the push), ``steps_to_recover`` (counting the pushed step, the steps after
    whose impact the distance stays below ``recovery_distance`` to the end of the walk;
    ``None`` if it never does or the walk fell), ``recovery_distance``, ``pushed`` (the
    window opened before the walk ended).
    """
    push = push or Push()
    x0 = np.array(orbit.x0, dtype=float)
    x_hat0 = velocity_error_start(x0, velocity_error)
    res = walk(
        model, observer, orbit, x0, x_hat0, steps=steps, name=name, push=push, settings=settings,
        update=update,
    )  # fmt: skip
    d = res.distances()
    after = d[push.step :]  # step starts after the pushed step's impact
    end = res.failure.t if res.failure is not None else float(res.t_starts[-1])
    pushed = res.push_window is not None and res.push_window[0] < end
    steps_to_recover: int | None = None
    if after.size and res.survived:
        above = np.flatnonzero(after > recovery_distance)
        first_ok = 0 if above.size == 0 else int(above[-1]) + 1
        if first_ok < after.size:
            steps_to_recover = first_ok + 1
    before = finite_or_none(float(d[push.step - 1])) if d.size >= push.step else None
    metrics = {
        "velocity_error": velocity_error,
        "recovery_distance": recovery_distance,
        "pushed": bool(pushed),
        "distance_before_push": before,
        "peak_deviation": finite_or_none(float(np.max(after))) if after.size else None,
        "peak_deviation_step": (int(np.argmax(after)) + push.step) if after.size else None,
        "steps_to_recover": steps_to_recover,
    }
    return _with_metrics(res, metrics)


@dataclass(frozen=True, eq=False)
class YawComparison:
    """Figs. 4-5: the same walk with and without the IMU yaw angles.

    Attributes:
        with_yaw: Walk with every IMU angle measured.
        without_yaw: Walk with roll and pitch only.
        last: Steps the settled values are summarized over.
    """

    with_yaw: WalkResult
    without_yaw: WalkResult
    last: int = SETTLE_STEPS

    @staticmethod
    def _settled(values: Array | None, last: int) -> dict[str, float | None]:
        if values is None:
            return {"value": None, "spread": None}
        tail = values[-last:]
        tail = tail[np.isfinite(tail)]
        if tail.size == 0:
            return {"value": None, "spread": None}
        return {"value": float(np.mean(tail)), "spread": float(np.ptp(tail))}

    def to_json(self) -> dict[str, Any]:
        """Both walks' metrics and the settled yaw error and heading of each."""
        out: dict[str, Any] = {}
        for key, res in (("with_yaw", self.with_yaw), ("without_yaw", self.without_yaw)):
            rec = res.to_json()
            rec["full_state_final_estimation_error"] = finite_or_none(
                float(res.estimation_error[-1])
            )
            rec["settled_yaw_estimation_error"] = self._settled(res.yaw_estimation_error, self.last)
            rec["settled_heading"] = self._settled(res.heading, self.last)
            out[key] = rec
        out["settle_steps"] = self.last
        return out


def compare_yaw_measurements(
    with_yaw: WalkResult, without_yaw: WalkResult, last: int = SETTLE_STEPS
) -> YawComparison:
    """Pair two walks (e.g. two :func:`velocity_error_walk` runs with different observers)."""
    if with_yaw.model != without_yaw.model:
        raise InvalidInput(f"yaw comparison of two models: {with_yaw.model}, {without_yaw.model}")
    return YawComparison(with_yaw, without_yaw, last)


#: A function building a walk from (model, observer, orbit); used by the bench.
Experiment = Callable[[Any, Observer, ClosedLoopOrbit], WalkResult]
