"""The paper's sec. 6 experiments (figs. 2-6) as a library: walks, metrics, figures.

:mod:`synth.experiments.walks` runs the observer-in-the-loop walks and computes their
metrics (frozen results with ``to_json()``); :mod:`synth.experiments.paper` holds the
paper's experiments built on them (velocity-error walk, push walk, yaw comparison);
:mod:`synth.experiments.figures` draws them with matplotlib's Agg backend;
:mod:`synth.experiments.contraction` measures a state feedback's per-stride contraction
from a start off the orbit. Any controller and observer can be passed in.
"""

from synth.control.observer import PAPER_VELOCITY_ERROR
from synth.experiments.contraction import stride_contraction
from synth.experiments.paper import (
    PAPER_STEPS,
    RECOVERY_DISTANCE,
    SETTLE_STEPS,
    YawComparison,
    compare_yaw_measurements,
    push_walk,
    velocity_error_walk,
)
from synth.experiments.walks import (
    PAPER_FORCE,
    PAPER_PUSH_STEP,
    Failure,
    Push,
    WalkResult,
    WalkSettings,
    WalkTrace,
    orbit_start_states,
    walk,
    yaw_coordinate,
)

__all__ = [
    "PAPER_FORCE",
    "PAPER_PUSH_STEP",
    "PAPER_STEPS",
    "PAPER_VELOCITY_ERROR",
    "RECOVERY_DISTANCE",
    "SETTLE_STEPS",
    "Failure",
    "Push",
    "WalkResult",
    "WalkSettings",
    "WalkTrace",
    "YawComparison",
    "compare_yaw_measurements",
    "orbit_start_states",
    "push_walk",
    "stride_contraction",
    "velocity_error_walk",
    "walk",
    "yaw_coordinate",
]
