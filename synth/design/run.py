"""Both syntheses on one orbit, re-verified by the CVODES reference route.

:func:`design` prepares one linearization (with the observer's measurements and seed)
and shares it between :func:`~synth.design.controller.synthesize_controller` and
:func:`~synth.design.observer.synthesize_observer`. The final spectral radius of each
is then recomputed by the independent reference route (:func:`reference_radius`,
variational equations integrated by CVODES, :mod:`synth.analysis.reference`) and
compared with ``REFERENCE_RTOL``.

``synth design MODEL`` (:mod:`synth.cli`) runs :func:`design` on the stored orbit with
the model's design settings (:mod:`synth.design.settings`) and writes a
:mod:`synth.design.results` file.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis.linearization import OrbitLinearization
from synth.analysis.sensitivity import observer_parameter_maps
from synth.control.feedback import require_model
from synth.control.virtual_constraints import VirtualConstraintController, output_gains
from synth.design.controller import synthesize_controller
from synth.design.event import design_event_layer
from synth.design.observer import seed_observer_gains, synthesize_observer
from synth.design.options import (
    DESIGN_COLLOCATION_TOL,
    REFERENCE_RTOL,
    ControllerOptions,
    EventOptions,
    ObserverOptions,
)
from synth.design.results import (
    DesignResult,
    SynthesisResult,
    controller_from_result,
    observer_from_result,
    orbit_hash,
)
from synth.design.tracking import reduce_index, yaw_index
from synth.errors import HybridSimulationError
from synth.spectra import spectral_radius

if TYPE_CHECKING:
    from synth.gaits.orbit import ClosedLoopOrbit

__all__ = ["reference_radius", "reference_jacobian", "design"]

Progress = Callable[[str], None]


def reference_radius(
    result: SynthesisResult,
    orbit: ClosedLoopOrbit,
    lin: OrbitLinearization,
    controller: VirtualConstraintController | None = None,
) -> float:
    """The final spectral radius of ``result`` by the CVODES reference route.

    ``spectral_radius`` of :func:`reference_jacobian` (same arguments).
    """
    return spectral_radius(reference_jacobian(result, orbit, lin, controller))


def reference_jacobian(
    result: SynthesisResult,
    orbit: ClosedLoopOrbit,
    lin: OrbitLinearization,
    controller: VirtualConstraintController | None = None,
) -> np.ndarray:
    """The final block of ``result`` by the CVODES reference route, ``(n, n)``.

    Controller: A11 of :func:`synth.analysis.reference.state_feedback_jacobian` with the
    designed xi and output gains; observer:
    :func:`~synth.analysis.reference.output_feedback_jacobian`'s A22 with the designed
    gains, feeding ``controller`` (default the orbit's). Reduced modulo yaw as the
    synthesis was. ``lin`` gives the model and the step times.
    """
    from synth.analysis.reference import output_feedback_jacobian, state_feedback_jacobian

    model = lin.model
    if result.kind == "controller":
        designed = controller_from_result(result, orbit)
        jac = state_feedback_jacobian(
            model, designed, orbit.domain, orbit.x0, step_times=lin.step_times
        )
        A = jac.A11
        if result.modulo_yaw:
            yaw = yaw_index(model, result.notes["yaw_coordinate"])
            A = reduce_index(A, jac.section.index(yaw))
    else:
        observer = observer_from_result(result, orbit, controller)
        A = output_feedback_jacobian(
            model, observer, orbit.domain, orbit.x0, step_times=lin.step_times
        ).A22
        if result.modulo_yaw:
            A = reduce_index(A, yaw_index(model, result.notes["yaw_coordinate"]))
    return A


def _relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def design(
    model: GeneratedModel,
    orbit: ClosedLoopOrbit,
    controller_options: ControllerOptions | None = ControllerOptions(),
    observer_options: ObserverOptions | None = ObserverOptions(),
    progress: Progress | None = None,
    reference: bool = True,
    loop: VirtualConstraintController | None = None,
    event_options: EventOptions | None = None,
) -> tuple[DesignResult, dict[str, float]]:
    """Both syntheses on ``orbit`` (either may be skipped with ``None``), and the layer.

    The observer's nonlinear test walks the synthesized controller's loop; without a
    controller synthesis, ``loop``'s (e.g. the stored design's; default the orbit's).

    One linearization is prepared (with the observer's measurements and seed), shared by
    both syntheses. The final spectral radii are re-verified by the CVODES route when
    ``reference`` (a mismatch beyond ``REFERENCE_RTOL`` is recorded in the result's
    notes as ``reference_agrees = False``; a reference integration that fails, e.g.
    CVODES giving up on stiff designed gains, as ``reference_error`` with a NaN
    reference, and the design is kept). With ``event_options`` the stride-level layer
    (:func:`synth.design.event.design_event_layer`) is designed last, on the
    continuous loop's controller, and stored as the result's ``event`` part.

    Returns:
        ``(result, seconds)`` with ``seconds["prepare"]`` the preparation time.

    Raises:
        InvalidInput: ``orbit`` is an orbit of another model (one line naming both).
    """
    require_model(model, orbit=orbit)
    domain = orbit.domain
    measurement = gains0 = None
    if observer_options is not None:
        measurement = observer_options.measurement(model)
        maps = observer_parameter_maps(model, measurement, domain)
        gains0 = seed_observer_gains(
            model, measurement, orbit.x0[: model.n_q], observer_options.bandwidth, maps
        )
    tols = [o.tol for o in (controller_options, observer_options) if o is not None]
    tol = min(tols, default=DESIGN_COLLOCATION_TOL)
    t0 = time.perf_counter()
    controller = orbit.controller
    if controller_options is not None and controller_options.settling_time is not None:
        # the design's own output dynamics: the orbit is the same, its Jacobians are not
        controller = controller.with_parameters(
            gains=output_gains(controller_options.settling_time)
        )
    if controller_options is None and observer_options is None:  # the layer alone
        seconds: dict[str, float] = {}
        event = _event_part(orbit, loop, event_options, progress, seconds)
        return DesignResult(None, None, _options_used(None, None, event_options), event), seconds
    lin = OrbitLinearization.prepare(
        model, controller, domain, orbit.x0, orbit.step_times,
        measurement=measurement, gains=gains0, tol=tol,
    )  # fmt: skip
    seconds = {"prepare": time.perf_counter() - t0}
    ctl = obs = None
    if controller_options is not None:
        ctl = synthesize_controller(lin, orbit, controller_options, progress)
    if observer_options is not None:
        # the nonlinear test walks the loop being designed
        tested = loop if ctl is None else controller_from_result(ctl, orbit)
        obs = synthesize_observer(lin, orbit, observer_options, progress, gains0, tested)
    if reference:
        checked: list[SynthesisResult | None] = []
        for res in (ctl, obs):
            if res is None:
                checked.append(None)
                continue
            t1 = time.perf_counter()
            notes = dict(res.notes)
            try:
                ref = reference_radius(res, orbit, lin, lin.controller)  # the design's gains
            except HybridSimulationError as exc:  # the check failed, the design stands
                ref = float("nan")
                notes["reference_error"] = " ".join(str(exc).split())
            res.seconds["reference"] = time.perf_counter() - t1
            rel = _relative(res.spectral_radius_final, ref)
            notes["reference_relative_difference"] = rel
            notes["reference_agrees"] = rel <= REFERENCE_RTOL  # False for a NaN reference
            checked.append(replace(res, spectral_radius_reference=ref, notes=notes))
        ctl, obs = checked
    continuous = loop if ctl is None else controller_from_result(ctl, orbit)
    event = _event_part(orbit, continuous, event_options, progress, seconds)
    opts = _options_used(controller_options, observer_options, event_options)
    return DesignResult(ctl, obs, opts, event), seconds


def _options_used(
    controller: ControllerOptions | None,
    observer: ObserverOptions | None,
    event: EventOptions | None,
) -> dict[str, Any]:
    """The options of the parts that ran, as plain values (``None``: not run)."""
    parts = {"controller": controller, "observer": observer, "event": event}
    return {k: None if v is None else asdict(v) for k, v in parts.items()}


def _event_part(
    orbit: ClosedLoopOrbit,
    continuous: VirtualConstraintController | None,
    options: EventOptions | None,
    progress: Progress | None,
    seconds: dict[str, float],
) -> dict[str, Any] | None:
    """The stride-level layer's record on the ``continuous`` controller, or ``None``.

    ``None`` when no layer is asked for; ``continuous`` defaults to the orbit's
    controller; the time goes to ``seconds["event"]``.
    """
    if options is None:
        return None
    t0 = time.perf_counter()
    layer = design_event_layer(
        orbit, continuous or orbit.controller, options, orbit_hash=orbit_hash(orbit)
    )
    if progress is not None:
        s = layer.summary()
        progress(
            f"  stride-level layer: rho {s['spectral_radius']:.4g} per stride "
            f"({'modulo yaw' if s['modulo_yaw'] else 'full state'}), certified "
            f"{s['certified_rate']:.4g}, max ||M^k|| {s['transient_bound']:.3g}"
        )
    seconds["event"] = time.perf_counter() - t0
    return layer.to_json()
