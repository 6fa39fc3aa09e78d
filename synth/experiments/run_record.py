"""The record of ``synth run``: its type, ``result.json`` and ``report.md``.

:class:`RunRecord` is what :func:`synth.experiments.pipeline.run_paper` returns: what the
run came from (the model, orbit and design hashes), its settings, the gait's and the
orbit's numbers, rho(A11) at xi0, the design's summaries, the walks' records, the stored
or measured robustness, the figures, the paper's numbers beside which the report shows
ours, and the time of each stage. :func:`save_run` writes it into the output folder as
``result.json`` (:meth:`RunRecord.to_json`) and ``report.md`` (:func:`report`);
:func:`load_run` reads ``result.json`` back with :func:`synth.persistence.read_record`,
refusing a malformed file with one :class:`RunFileError` line ``<file>: <field>:
<problem>``.

The design's summaries, the walks' records and the robustness summary are the objects
of their own modules (:meth:`synth.design.results.SynthesisResult.summary`,
:meth:`synth.experiments.walks.WalkResult.to_json`,
:meth:`synth.experiments.robustness.RobustnessResult.to_json`); here they are JSON
objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modelgen.files import write_text_atomic
from synth.persistence import (
    DataFileError,
    file_fields,
    plain,
    read_json,
    read_record,
    write_json,
)

__all__ = [
    "RESULT_FILE",
    "RUN_FORMAT",
    "GaitSummary",
    "InitialSpectra",
    "OrbitSummary",
    "RecordedSettings",
    "RunFileError",
    "RunRecord",
    "StageTime",
    "load_run",
    "report",
    "save_run",
]

#: Version of the JSON layout of ``result.json`` (:meth:`RunRecord.to_json`).
RUN_FORMAT = 1
#: File name of the record in a run's output folder (beside ``report.md``).
RESULT_FILE = "result.json"


class RunFileError(DataFileError):
    """A ``result.json`` is unreadable or has an invalid field (one line)."""


@dataclass(frozen=True)
class StageTime:
    """How long a stage took and whether it used a stored file.

    Attributes:
        seconds: Wall time, s.
        cached: The stage used a stored file instead of computing it.
    """

    seconds: float
    cached: bool


@dataclass(frozen=True)
class RecordedSettings:
    """The run's settings that change its numbers.

    Attributes:
        steps: Steps of every walk.
        mu: Friction coefficient enforced in the walks.
        redesign: Whether the syntheses ran (else the stored design was used).
        modulo_yaw: The redesign's choice of stability modulo yaw (``None``: no
            redesign, or the design settings decided).
        yaw_measurements: The redesign's choice of the IMU yaw angles (as above).
    """

    steps: int
    mu: float
    redesign: bool
    modulo_yaw: bool | None = None
    yaw_measurements: bool | None = None


@dataclass(frozen=True)
class GaitSummary:
    """The gait's speed (m/s), step time (s) and cost of mechanical transport (1)."""

    speed: float
    step_time: float
    cmt: float


@dataclass(frozen=True)
class OrbitSummary:
    """The orbit's exactness measures (relative, :class:`synth.gaits.orbit.ClosedLoopOrbit`)."""

    periodicity_error: float
    invariance_error: float


@dataclass(frozen=True)
class InitialSpectra:
    """rho(A11) at xi0 (``H = B^T``), per stride and per step (its square root)."""

    A11_xi0_per_stride: float
    A11_xi0_per_step: float


@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """One ``synth run``: the fields of ``result.json`` in file order.

    Attributes:
        model: Model name.
        lineage: ``model_hash``, ``orbit_hash``, ``design_hash`` (empty: no design file)
            of what the run used, as ``synth robustness`` records them.
        spec: The robot spec of a user model, ``None`` for a built-in one.
        settings: The settings that change the numbers.
        gait: The gait's numbers. orbit: The orbit's. spectra: rho(A11) at xi0.
        source: Where the controller and observer came from (one line).
        controller: The controller design's summary (with ``reverified``: its rho and
            ``W`` re-checked on the CVODES route; ``modulo_yaw``; ``made_by``), or
            ``None`` without a controller design.
        observer: The observer design's summary, or ``None``.
        observer_source: The seed observer used when the design holds none, or ``None``.
        modulo_yaw_observers: The observers designed without the IMU yaw angles (figs.
            4-5), by measurement set: each summary with its ``measurement`` (bodies and
            components) and whether it was ``cached``; the walk of each is the
            experiment of the same name.
        event: The stride-level layer's summary (:meth:`synth.design.event.EventDesign.
            summary`), or ``None`` without one; the experiments then also ran without it
            (``*_continuous``).
        experiments: The walks' records by name (their first ten per-step values).
        robustness: The robustness summary (``of_stored_design``: measured on this
            design), or ``None`` when none is stored.
        figures: File names of the figures drawn, by figure.
        figures_skipped: Why each figure not drawn was skipped.
        animations: File names of the walks' HTML animations, by experiment.
        animations_skipped: Why each walk without an animation has none.
        paper: The paper's numbers the report compares with.
        stages: Time of each stage, in the order they ran.
    """

    model: str
    lineage: dict[str, str]
    spec: str | None
    settings: RecordedSettings
    gait: GaitSummary
    orbit: OrbitSummary
    spectra: InitialSpectra
    source: str
    controller: dict[str, Any] | None
    observer: dict[str, Any] | None
    observer_source: str | None = None
    modulo_yaw_observers: dict[str, dict[str, Any]] = field(default_factory=dict)
    event: dict[str, Any] | None = None
    experiments: dict[str, dict[str, Any]]
    robustness: dict[str, Any] | None
    figures: dict[str, str]
    figures_skipped: dict[str, str]
    animations: dict[str, str] = field(default_factory=dict)
    animations_skipped: dict[str, str] = field(default_factory=dict)
    paper: dict[str, Any]
    stages: dict[str, StageTime]

    def to_json(self) -> dict[str, Any]:
        """The object of ``result.json``: ``format`` and the fields (plain JSON)."""
        return {"format": RUN_FORMAT, **plain(self)}

    @classmethod
    def from_json(cls, record: Any, source: str = "<result>") -> RunRecord:
        """Rebuild from :meth:`to_json`'s object.

        Raises:
            RunFileError: One line ``<source>: <field>: <problem>``.
        """
        fields = file_fields(record, source, (RUN_FORMAT,), RunFileError, "run")
        return read_record(cls, fields, source, error=RunFileError)


def save_run(record: RunRecord, folder: Path) -> Path:
    """Write ``result.json`` and ``report.md`` into ``folder`` (each atomically).

    Returns:
        The path of ``result.json``.
    """
    path = write_json(folder / RESULT_FILE, record.to_json())
    write_text_atomic(folder / "report.md", report(record))
    return path


def load_run(path: Path) -> RunRecord:
    """Read a ``result.json`` (a file, or the run's output folder holding it).

    Raises:
        RunFileError: One line naming the file and the field at fault.
    """
    file = path / RESULT_FILE if path.is_dir() else path
    return RunRecord.from_json(read_json(file, RunFileError), str(file))


def _num(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


def report(record: RunRecord) -> str:
    """``report.md``: what ran, our numbers beside the paper's, the figures."""
    lines = [f"# synth run {record.model}", ""]
    stages = ", ".join(
        f"{k} {v.seconds:.1f} s" + (" (cached)" if v.cached else "")
        for k, v in record.stages.items()
    )
    lines += [f"Stages: {stages}.", "", f"Design: {record.source}."]
    if record.observer_source:
        lines.append(f"Observer: {record.observer_source}.")
    lines += ["", "## Spectral radii (per step; per stride = per step squared)", "",
              "| | ours, initial | ours, final | paper, initial | paper, final |",
              "|---|---|---|---|---|"]  # fmt: skip
    paper = record.paper
    for kind, part in (("controller", record.controller), ("observer", record.observer)):
        ref = paper[f"{kind}_rho_per_step"]
        if part is None:
            lines.append(f"| {kind} | not designed | | {ref['initial']} | {ref['final']} |")
            continue
        step = part["spectral_radius_per_step"]
        extra = " (modulo yaw)" if part.get("modulo_yaw") else ""
        lines.append(
            f"| {kind}{extra}, {part['made_by']} | {_num(step['initial'])} | "
            f"{_num(step['final'])} | {ref['initial']} | {ref['final']} |"
        )
    for name, part in record.modulo_yaw_observers.items():
        iterations = paper["observer_rho_per_step"].get("iterations", "–")  # with yaw
        step = part["spectral_radius_per_step"]
        measured = "+".join(part["measurement"]["components"])
        lines.append(
            f"| observer {name} ({measured}; A22 modulo yaw), {part['iterations']} iterations"
            f" (paper, with yaw: {iterations}) | {_num(step['initial'])} | "
            f"{_num(step['final'])} | | |"
        )
    layer = record.event
    if layer is not None:
        metric = "modulo yaw" if layer["modulo_yaw"] else "full state"
        lines.append(
            f"| stride-level layer ({metric}), periodic LMI | | "
            f"{_num(layer['spectral_radius_per_step'])} | | |"
        )
    xi0 = record.spectra.A11_xi0_per_step
    lines += ["", f"At xi0 (H = B^T): rho(A11) per step {_num(xi0)} (paper 4.0307)."]
    ctl = record.controller
    if ctl is not None:
        lines += ["", f"Controller transient max_k ||A11^k|| = {_num(ctl.get('transient_bound'))}"
                  f" (certified rate {_num(ctl.get('certified_rate'))}, kappa "
                  f"{_num(ctl.get('kappa'))}).", ""]  # fmt: skip
    if layer is not None:
        lines += [f"Stride-level layer: rho {_num(layer['spectral_radius'])} per stride "
                  f"(certified {_num(layer['certified_rate'])}, max_k ||M^k|| = "
                  f"{_num(layer['transient_bound'])}, |beta_i| <= {_num(layer['beta_max'])} "
                  "rad); the `*_continuous` walks run without it.", ""]  # fmt: skip
    lines += ["## Experiments (friction cone mu = " + _num(record.settings.mu) + ")", "",
              "| experiment | survived | steps | final distance | final estimation error |"
              " peak torque (x orbit) | peak friction ratio |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    # xi0's walk is expected to fall when xi0 is unstable
    expected = f"; expected: rho(A11) at xi0 {_num(xi0)} per step" if xi0 > 1.0 else ""
    for name, exp in record.experiments.items():
        phys = exp.get("physical", {})
        fell = "" if exp["survived"] else (
            f" (fell in step {exp['failure']['step']}: {exp['failure']['error']}"
            + (expected if name == "initial_controller" else "") + ")")  # fmt: skip
        lines.append(
            f"| {name} | {'yes' if exp['survived'] else 'no' + fell} | {exp['steps']} | "
            f"{_num(exp['final_distance'])} | {_num(exp['final_estimation_error'])} | "
            f"{_num(phys.get('peak_torque'))} N m ({_num(phys.get('peak_torque_ratio'), 3)}) | "
            f"{_num(phys.get('peak_friction_ratio'), 3)} |"
        )
    push = paper["push"]
    lines += ["", f"The paper's fig. 3 walker survives a {push['force_N']:g} N push during "
              f"{push['fraction_of_step']:.0%} of step {push['step']}.", ""]  # fmt: skip
    rob = record.robustness
    if rob is None:
        lines += ["Robustness: not measured (run `synth robustness " + record.model + "`).", ""]
    else:
        which = "this design" if rob.get("of_stored_design") else "another design"
        lines += [f"Robustness ({which}): push tolerance {rob.get('push_tolerance')} N; "
                  f"basin (converged) {rob.get('basin')}; survived {rob.get('survival')}.",
                  ""]  # fmt: skip
        if rob.get("push_map"):
            lines += [f"![push map]({rob['push_map']})", ""]
        if rob.get("convergence"):
            lines += [f"![convergence after perturbations]({rob['convergence']})", ""]
    if record.figures or record.figures_skipped:
        lines += ["## Figures", ""]
        lines += [f"![{name}]({path})" for name, path in record.figures.items()]
        lines += [f"- {name}: not drawn ({why})" for name, why in record.figures_skipped.items()]
        lines.append("")
    if record.animations or record.animations_skipped:
        lines += ["## Animations", "",
                  "Each walk as a self-contained 3D page (open it in a browser, offline): "
                  "play, pause and a time slider, at real time.", ""]  # fmt: skip
        for name, path in record.animations.items():
            lines.append(f"- [{name}]({path}){_fig6(record, name)}")
        lines += [f"- {name}: none ({why})" for name, why in record.animations_skipped.items()]
        lines.append("")
    return "\n".join(lines)


def _fig6(record: RunRecord, experiment: str) -> str:
    """What of the paper's fig. 6 (the 90 % velocity-error walk) an animation shows.

    With a stride-level layer the run walks fig. 6 twice: with the layer (its metric,
    full state unless it is modulo yaw) and with the paper's continuous loop alone
    (``velocity_error_continuous``, modulo yaw unless the controller holds yaw).
    """
    layer, ctl = record.event, record.controller
    if experiment == "velocity_error" and layer is None:
        return ": the paper's fig. 6 as an animation"
    if experiment == "velocity_error" and layer is not None:
        metric = "modulo yaw" if layer["modulo_yaw"] else "full state"
        return f": the paper's fig. 6 as an animation, {metric} (with the stride-level layer)"
    if experiment == "velocity_error_continuous":
        metric = "modulo yaw" if ctl is None or ctl.get("modulo_yaw", True) else "full state"
        return (
            f": the paper's fig. 6 as an animation, {metric} (the continuous loop, "
            "without the stride-level layer)"
        )
    return ""
