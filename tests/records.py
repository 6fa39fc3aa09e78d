"""Records built by hand for the file-format tests (no measurement or run needed)."""

from __future__ import annotations

from synth.experiments.robustness import (
    RobustnessResult,
    RobustnessSettings,
    RunOutcome,
    RunSpec,
)

__all__ = ["measurement"]


def _outcome(spec: RunSpec, distances: tuple[float, ...], fell: bool) -> RunOutcome:
    failure = {"error": "ContactInfeasible", "message": "friction exceeded", "step": 3, "t": 0.9}
    peaks = (None,) * 4 if fell and not distances else (12.5, 0.31, 40.0, 0.02)  # N m, 1, N, m
    return RunOutcome(
        spec=spec, survived=not fell, converged=not fell and distances[-1] < 1e-6,
        strides=len(distances), distances=distances, failure=failure if fell else None,
        peak_torque=peaks[0], peak_friction_ratio=peaks[1], min_normal_force=peaks[2],
        min_clearance=peaks[3], seconds=0.25,
    )  # fmt: skip


def measurement(model: str = "fivelink", lineage: dict[str, str] | None = None) -> RobustnessResult:
    """A small measurement built by hand: every kind of run, a fall, a missing peak."""
    settings = RobustnessSettings(epsilons=(1e-3,), n=1, modes=("all",), push_strides=3)
    basin = (
        _outcome(RunSpec("basin", "state_feedback", 30, eps=1e-3, mode="all"), (1e-4, 1e-7), False),
        _outcome(RunSpec("basin", "observer", 30, eps=1e-3, mode="all"), (), True),
    )
    pushes = (_outcome(RunSpec("push", "observer", 3, force=(8.0, 0.0, 0.0)), (0.1,), False),)
    paper = _outcome(RunSpec("push", "observer", 3, force=(70.0, 0.0, 0.0)), (0.2, 0.01), True)
    push_map = (_outcome(RunSpec("map", "observer", 8, force=(0.0, -25.0, 0.0), onset=0.5),
                         (0.3,), False),)  # fmt: skip
    return RobustnessResult(
        model=model, source="xi0 (no design file)", settings=settings,
        lineage=lineage or {"model_hash": "a" * 64, "orbit_hash": "b" * 64, "design_hash": ""},
        basin={"0.001": {"state_feedback": 1.0, "observer": 0.0}}, basin_runs=basin,
        push_tolerance={"+x": 8.0, "-x": None, "+y": 16.0, "-y": 8.0}, push_runs=pushes,
        paper_push=paper, push_map=push_map, orbit_peak_torque=25.0, seconds=3.5, workers=2,
        failures={"0.001/observer": {"ContactInfeasible": 1}}, stride_steps=1,
        push_tolerance_contradicted={"-y": [25.0]}, figures={"push_map": "/tmp/map.png"},
    )  # fmt: skip
