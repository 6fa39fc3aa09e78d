"""Design results: what a synthesis found, saved as JSON and loaded back into objects.

A :class:`SynthesisResult` holds one synthesis (the controller's ``xi`` or the
observer's ``(L0, eps)``): its parameters per domain, the rates and spectra of every
BMI iteration (:class:`DesignIteration`), the certificate of the final true Jacobian
(:class:`CertificateRecord`), the nonlinear check, the timings, and the model and orbit
hashes it was computed for. A :class:`DesignResult` pairs the two. Every record has
``to_json()`` and ``from_json()``, the latter :func:`synth.persistence.read_record` by
the fields' annotations. :func:`save_result` writes one JSON file atomically
(:func:`synth.persistence.write_json`) and :func:`load_result` reads it back, refusing a
malformed file with one :class:`DesignFileError` line ``<file>: <field>: <problem>``;
:func:`controller_from_result` and :func:`observer_from_result` rebuild the
:class:`~synth.control.virtual_constraints.VirtualConstraintController` and
:class:`~synth.control.observer.Observer` on the stored orbit, refusing (one line) a
file made for another build of the model or another orbit.

Complex eigenvalues are stored as ``[re, im]`` pairs; arrays as nested lists. Units:
spectral radii are dimensionless, feedback gains ``||du/dx||_2`` mix N m/rad and
N m s/rad, times are s.

*Non-finite numbers.* A result holds NaN where nothing was computed (the reference
radius of an unchecked synthesis, the hull distance without BMI steps, the radius of a
step that was not tried) and may hold infinities (screening radii of singular outputs).
The files are strict JSON: each non-finite float is written as ``null`` and listed
under ``"non_finite"`` as ``[path, "nan" | "inf" | "-inf"]``, with ``path`` the keys
and list indices leading to it; loading puts the same values back, so no number changes
(a bare ``null`` alone could not tell NaN from a field that is ``None``).

*Formats.* Only the layout :data:`RESULT_FORMAT` is read (:data:`READABLE_FORMATS`): a
file of another layout is refused in one line naming ``synth design``, which writes it
again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Self, cast, get_args

import numpy as np

from synth.errors import InvalidInput
from synth.persistence import (
    DataFileError,
    file_fields,
    finite_or_none,
    model_file,
    read_json,
    read_record,
    record_hash,
    write_json,
)

if TYPE_CHECKING:
    from modelgen.runtime import GeneratedModel
    from synth.control.observer import Observer
    from synth.control.virtual_constraints import VirtualConstraintController
    from synth.design.event import EventDesign
    from synth.gaits.orbit import ClosedLoopOrbit

__all__ = [
    "RESULT_FORMAT",
    "READABLE_FORMATS",
    "DesignFileError",
    "CertificateRecord",
    "DesignIteration",
    "SynthesisResult",
    "DesignResult",
    "orbit_hash",
    "eigenvalue_pairs",
    "save_result",
    "load_result",
    "controller_from_result",
    "observer_from_result",
    "design_path",
    "stored_design",
    "event_from_result",
    "modulo_yaw_observer_from_result",
    "stored_event",
]

#: Version of the JSON layout written by :func:`save_result` (strict JSON, see above):
#: iterations of the joint BMI step (certified rates), the final Lyapunov weight and
#: the transient bound.
RESULT_FORMAT = 3
#: Versions :func:`load_result` reads: the one it writes.
READABLE_FORMATS = (RESULT_FORMAT,)

Kind = Literal["controller", "observer"]
#: How a synthesis found its parameters (:attr:`SynthesisResult.method`).
Method = Literal["bmi", "trace", "bounded", "bfgs", "gait-fixed"]


class DesignFileError(DataFileError):
    """A design result file is unreadable or has an invalid field (one line)."""


def orbit_hash(orbit: ClosedLoopOrbit) -> str:
    """SHA-256 of the orbit's JSON record (``ClosedLoopOrbit.record``): what a design used."""
    return record_hash(orbit.record)


def eigenvalue_pairs(values: Sequence[complex] | np.ndarray) -> list[list[float]]:
    """Eigenvalues as ``[re, im]`` pairs (the stored form)."""
    return [[float(np.real(z)), float(np.imag(z))] for z in values]


class _FlatRecord:
    """``to_json``/``from_json`` of a frozen dataclass of plain fields."""

    #: Field name of the record in error messages.
    WHERE: ClassVar[str]

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-ready dictionary (inverse of :meth:`from_json`)."""
        return asdict(cast(Any, self))

    @classmethod
    def from_json(cls, record: Any, source: str = "<record>") -> Self:
        """Rebuild from :meth:`to_json`'s dictionary; :class:`DesignFileError` if malformed."""
        return read_record(cls, record, source, cls.WHERE, DesignFileError)


@dataclass(frozen=True)
class DesignIteration(_FlatRecord):
    """One BMI iteration of a synthesis, accepted or rejected.

    Attributes:
        iteration: Index (rejected steps count too).
        accepted: Whether the parameters moved.
        radius_before: True spectral radius at the current parameters.
        radius: True spectral radius at the trial parameters (recomputed, never the
            linear model's); NaN when no step was tried.
        predicted_radius: Spectral radius of the linear model at the trial.
        rate_before: Certified rate of the current true Jacobian with its weight ``W``.
        rate: Certified rate of the trial's true Jacobian with the step's ``W`` (NaN: no
            trial): ``||A^k|| <= sqrt(cond W) rate^k``.
        predicted_rate: The rate the step certified for the linear model.
        gamma: The paper's decay rate of LMI (42), ``1 - predicted_rate^2``.
        transient_bound: ``sqrt(cond W)`` when ``rate < 1`` (the certified bound on
            ``max_k ||A^k||``), else ``inf``.
        W_condition: ``cond(W)`` (at most the setting ``kappa``).
        lmi_margin: The step's LMI slack in numpy, ``predicted_rate^2 - ||L^-1 Abar L||^2``.
        delta_norm: ``||Delta||`` in the synthesis coordinates.
        trust_radius: Trust radius of the step.
        feedback: Controller: largest ``||du/dx||_2`` over the orbit at the trial,
            relative to its initial value; observer: ``None``.
        error_estimate: Collocation error estimate of the true Jacobian at the trial.
        eigenvalues: The largest-modulus eigenvalues at the trial, ``[re, im]`` pairs.
        why: Reason for a rejection (empty if accepted).
        solves: SDPs of the step (bisection on the rate).
        seconds: Wall time of the iteration, s.
        step_scale: The parameters moved by ``step_scale * Delta`` (extrapolation of the
            step; 1: the plain step); ``radius`` and ``rate`` are at that point.
        evaluations: True Jacobians evaluated in the iteration.
    """

    WHERE: ClassVar[str] = "iteration"

    iteration: int
    accepted: bool
    radius_before: float
    radius: float
    predicted_radius: float
    rate_before: float
    rate: float
    predicted_rate: float
    gamma: float
    transient_bound: float
    W_condition: float
    lmi_margin: float
    delta_norm: float
    trust_radius: float
    feedback: float | None
    error_estimate: float
    eigenvalues: list[list[float]]
    why: str
    solves: int
    seconds: float
    step_scale: float = 1.0
    evaluations: int = 1

    def line(self, kind: str) -> str:
        """The progress line: rate and rho before and after, step, cond(W), seconds."""
        fb = "" if self.feedback is None else f", feedback {self.feedback:.3g}x"
        verdict = "accepted" if self.accepted else f"rejected ({self.why})"
        return (
            f"{kind} iter {self.iteration}: rate {self.rate_before:.6g} -> {self.rate:.6g} "
            f"(certified {self.predicted_rate:.4g}), rho {self.radius_before:.6g} -> "
            f"{self.radius:.6g}, |Delta| {self.delta_norm:.3g} (r {self.trust_radius:.3g})"
            + (f" x{self.step_scale:g}" if self.step_scale != 1.0 else "")
            + f", cond(W) {self.W_condition:.3g}{fb}, {verdict}, {self.seconds:.2f} s"
        )


@dataclass(frozen=True)
class CertificateRecord(_FlatRecord):
    """The stored part of :class:`synth.synthesis.certificates.Certificate`.

    Attributes:
        hull_feasible: Theorem 2's condition, ``A`` in the hull of the linear models.
        hull_distance: Entrywise distance of ``A`` to that hull (0 inside).
        lyapunov_rate: ``||L^-1 A L||_2`` with the last step's ``W = L L^T``.
        common_certificate: Hull membership with every active vertex at rate < 1.
        stable: ``lyapunov_rate < 1``: a proof that the true ``A`` is Schur.
        W_condition: ``cond(W)``.
        vertices: Number of linear models in the hull.
    """

    WHERE: ClassVar[str] = "certificate"

    hull_feasible: bool
    hull_distance: float
    lyapunov_rate: float
    common_certificate: bool
    stable: bool
    W_condition: float
    vertices: int


@dataclass(frozen=True)
class SynthesisResult:
    """One synthesis (controller or observer) and everything needed to check it.

    Attributes:
        kind: ``"controller"`` (``xi``) or ``"observer"`` (``eta = (vec L0, eps)``).
        model: Model name. model_hash: ``model.meta["hash"]``.
        orbit_hash: :func:`orbit_hash` of the orbit the design was made on.
        modulo_yaw: Whether the BMI ran on the Jacobian without its yaw row and column
            (Remark 9).
        measurement: Observer: ``{"bodies": [...], "components": [...]}``; else ``None``.
        parameters: Final parameters per domain: controller ``{"xi": {d: vec H_d},
            "gains": [k0, k1]}`` (the output gains the design was made with),
            observer ``{"L0": {d: (n_x, zeta)}, "eps": {d: eps_d}}`` (plain lists).
        initial_parameters: The same at the start.
        parameter_count: Size of the parameter vector (symmetric maps).
        effective_parameters: Gauge-fixed directions the BMI used.
        sensitivity_rank: Numerical rank of the sensitivities at the start
            (:func:`synth.synthesis.bmi.sensitivity_basis`).
        gauge: How the gauge was fixed (one line).
        target_radius: The requested spectral radius.
        spectral_radius_initial: True spectral radius at the start.
        spectral_radius_final: True spectral radius at the end (recomputed).
        spectral_radius_reference: The final one by the CVODES reference route (NaN if
            not computed).
        eigenvalues_initial, eigenvalues_final: Spectra, ``[re, im]`` pairs by modulus.
        converged: ``spectral_radius_final <= target_radius``.
        reason: Why the iteration stopped (one line).
        iterations: One :class:`DesignIteration` per BMI step.
        method: How the parameters were found: ``"bmi"`` (the joint BMI steps),
            ``"trace"`` (BFGS on the trace-certified rate), ``"bounded"`` (BFGS on the
            true rho with the transient bounded), ``"bfgs"`` (BFGS on the true rho), or
            ``"gait-fixed"`` (the controller's ``A11`` does not depend on ``H``: nothing
            was moved). Files of format 3 without this field hold it as
            ``notes["method"]``, which then sets it (``"fixed by the gait"`` is
            ``"gait-fixed"``).
        feedback_initial: Controller: largest ``||du/dx||_2`` over the orbit at the start.
        feedback_final: ... at the end. feedback_limit: The cap ``factor * initial``.
        certificate: The final certificate, or ``None`` if no step was accepted.
        kappa: Transient cap of the certificates, ``I <= W <= kappa I``.
        certified_rate: ``||L^-1 A L||_2`` of the final true Jacobian with :attr:`W`.
        transient_bound: ``max_k ||A^k||_2`` of the final true Jacobian, computed directly
            (:func:`synth.synthesis.bmi.transient_bound`).
        W: The Lyapunov weight certifying the final Jacobian ``(n, n)`` (nested lists;
            re-check ``A W A^T <= certified_rate^2 W`` with it), or ``None``.
        nonlinear: The nonlinear check (observer:
            :func:`~synth.design.observer.estimation_error_test` fields),
            or ``None``.
        reprepares: How often the collocation mesh was re-prepared.
        seconds: Wall times, s: ``synthesis`` (after prepare), ``certificate``,
            ``reference``, ``nonlinear``.
        notes: Diagnostics worth reading (e.g. the yaw column error in modulo-yaw mode).
    """

    kind: Kind
    model: str
    model_hash: str
    orbit_hash: str
    modulo_yaw: bool
    measurement: dict[str, list[str]] | None
    parameters: dict[str, Any]
    initial_parameters: dict[str, Any]
    parameter_count: int
    effective_parameters: int
    sensitivity_rank: int
    gauge: str
    target_radius: float
    spectral_radius_initial: float
    spectral_radius_final: float
    spectral_radius_reference: float
    eigenvalues_initial: list[list[float]]
    eigenvalues_final: list[list[float]]
    converged: bool
    reason: str
    iterations: tuple[DesignIteration, ...]
    method: Method = "bmi"
    feedback_initial: float | None = None
    feedback_final: float | None = None
    feedback_limit: float | None = None
    certificate: CertificateRecord | None = None
    kappa: float = float("nan")
    certified_rate: float = float("nan")
    transient_bound: float = float("nan")
    W: list[list[float]] | None = None
    nonlinear: dict[str, Any] | None = None
    reprepares: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    notes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Move a format-3 file's ``notes["method"]`` into :attr:`method`."""
        legacy = self.notes.get("method")
        if legacy is None:
            return
        method = "gait-fixed" if legacy == "fixed by the gait" else legacy
        if method not in get_args(Method):
            raise InvalidInput(
                f"{self.model}: {self.kind} design: notes.method: unknown method {legacy!r}"
            )
        object.__setattr__(self, "method", method)
        object.__setattr__(self, "notes", {k: v for k, v in self.notes.items() if k != "method"})

    @property
    def accepted_iterations(self) -> int:
        """Number of accepted BMI steps."""
        return sum(1 for it in self.iterations if it.accepted)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` object of ``synth design`` for this synthesis."""
        cert = self.certificate
        return {
            "spectral_radius_initial": self.spectral_radius_initial,
            "spectral_radius_final": self.spectral_radius_final,
            "spectral_radius_reference": finite_or_none(self.spectral_radius_reference),
            # the stride map is two steps of a symmetric gait: rho_stride = rho_step^2
            "spectral_radius_per_step": {
                "initial": math.sqrt(self.spectral_radius_initial),
                "final": math.sqrt(self.spectral_radius_final),
            },
            "transient_bound": finite_or_none(self.transient_bound),
            "certified_rate": finite_or_none(self.certified_rate),
            "kappa": finite_or_none(self.kappa),
            "target_radius": self.target_radius,
            "converged": self.converged,
            "reason": self.reason,
            "iterations": len(self.iterations),
            "accepted_iterations": self.accepted_iterations,
            "effective_parameters": self.effective_parameters,
            "seconds": self.seconds.get("synthesis", float("nan")),
            "certificate": {
                "hull_feasible": None if cert is None else cert.hull_feasible,
                "hull_distance": None if cert is None else cert.hull_distance,
                "lyapunov_rate": None if cert is None else cert.lyapunov_rate,
                "stable": None if cert is None else cert.stable,
            },
            "feedback_ratio": (
                None
                if self.feedback_final is None or self.feedback_initial is None
                else self.feedback_final / self.feedback_initial
            ),
            "nonlinear": self.nonlinear,
        }

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-ready dictionary (inverse of :meth:`from_json`)."""
        out = asdict(self)
        out["iterations"] = [it.to_json() for it in self.iterations]
        out["certificate"] = None if self.certificate is None else self.certificate.to_json()
        return out

    @classmethod
    def from_json(
        cls, record: Any, source: str = "<record>", where: str = "result"
    ) -> SynthesisResult:
        """Rebuild from :meth:`to_json`'s dictionary.

        Raises:
            DesignFileError: ``<source>: <where>.<field>: <problem>`` for a missing,
                unknown or mistyped field.
        """
        return read_record(cls, record, source, where, DesignFileError)


@dataclass(frozen=True)
class DesignResult:
    """A controller synthesis and an observer synthesis of one model and orbit.

    Attributes:
        controller: The controller's :class:`SynthesisResult` (``None`` if not run).
        observer: The observer's (``None`` if not run).
        options: The options used (plain values).
        event: The stride-level layer (:meth:`synth.design.event.EventDesign.to_json`;
            rebuilt on the model by :func:`event_from_result`), ``None`` if not designed.
        modulo_yaw_observers: Observers designed without the IMU yaw angles (Remark 9),
            by measurement set (:data:`~synth.design.options.MODULO_YAW_SETS`): each its
            own part beside the loop's observer, made for the stored controller (its
            ``notes["controller_hash"]``; :func:`modulo_yaw_observer_from_result`).
    """

    controller: SynthesisResult | None
    observer: SynthesisResult | None
    options: dict[str, Any] = field(default_factory=dict)
    event: dict[str, Any] | None = None
    modulo_yaw_observers: dict[str, SynthesisResult] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """``{"controller": ..., "observer": ...}`` of the ``--json`` output."""
        return {
            "controller": None if self.controller is None else self.controller.summary(),
            "observer": None if self.observer is None else self.observer.summary(),
        }

    def to_json(self) -> dict[str, Any]:
        """The parts as plain values (inverse of :meth:`from_json`)."""
        return {
            "options": self.options,
            "controller": None if self.controller is None else self.controller.to_json(),
            "observer": None if self.observer is None else self.observer.to_json(),
            "event": self.event,
            "modulo_yaw_observers": {k: v.to_json() for k, v in self.modulo_yaw_observers.items()},
        }

    @classmethod
    def from_json(cls, record: Any, source: str = "<record>") -> DesignResult:
        """Rebuild from :meth:`to_json`'s dictionary; :class:`DesignFileError` if malformed."""
        result = read_record(cls, record, source, error=DesignFileError)
        for kind in ("controller", "observer"):
            part = getattr(result, kind)
            if part is not None and part.kind != kind:
                raise DesignFileError(source, f"{kind}.kind", f"must be {kind!r}")
        for name, part in result.modulo_yaw_observers.items():
            where = f"modulo_yaw_observers.{name}"
            if part.kind != "observer" or not part.modulo_yaw:
                raise DesignFileError(source, where, "must be an observer designed modulo yaw")
            if not isinstance(part.notes.get("controller_hash"), str):
                raise DesignFileError(source, f"{where}.notes.controller_hash", "missing")
        return result


# ---------------------------------------------------------------- files
def _strict(value: Any, path: list[Any], found: list[list[Any]]) -> Any:
    """``value`` with each non-finite float as ``None``; ``found`` gets ``[path, text]``."""
    if isinstance(value, dict):
        return {k: _strict(v, [*path, k], found) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v, [*path, i], found) for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        found.append([path, repr(value)])  # 'nan', 'inf' or '-inf'
        return None
    return value


def _restore(record: Any, entries: Any, source: str) -> None:
    """Put the non-finite floats listed by :func:`_strict` back into ``record``."""
    if not isinstance(entries, list):
        raise DesignFileError(source, "non_finite", "must be a list of [path, value]")
    for k, entry in enumerate(entries):
        where = f"non_finite[{k}]"
        if (
            not isinstance(entry, list)
            or len(entry) != 2
            or not isinstance(entry[0], list)
            or not entry[0]
            or entry[1] not in ("nan", "inf", "-inf")
        ):
            raise DesignFileError(source, where, 'must be [path, "nan" | "inf" | "-inf"]')
        *parents, last = entry[0]
        node = record
        try:
            for key in parents:
                node = node[key]
            if node[last] is not None:
                raise DesignFileError(source, where, "the path does not lead to a null")
        except (KeyError, IndexError, TypeError):
            raise DesignFileError(source, where, "the path leads nowhere") from None
        node[last] = float(entry[1])


def save_result(result: DesignResult, path: str | Path) -> Path:
    """Write ``result`` as one strict JSON file, atomically (module docstring)."""
    found: list[list[Any]] = []
    record = _strict({"format": RESULT_FORMAT, **result.to_json()}, [], found)
    record["non_finite"] = found
    return write_json(path, record)


def load_result(path: str | Path) -> DesignResult:
    """Read a file written by :func:`save_result` (formats ``READABLE_FORMATS``).

    Raises:
        DesignFileError: One line ``<file>: <field>: <problem>``.
    """
    source = str(path)
    record = file_fields(
        read_json(path, DesignFileError), source, READABLE_FORMATS, DesignFileError, "design"
    )
    _restore(record, record.pop("non_finite", []), source)
    return DesignResult.from_json(record, source)


def _check_build(result: SynthesisResult, orbit: ClosedLoopOrbit) -> None:
    """Refuse a design of another model build or orbit (stale: ``synth design`` refreshes)."""
    model = orbit.controller.model
    where = f"{result.model}: {result.kind} design"
    if result.model_hash != model.meta["hash"]:
        raise DesignFileError(
            where,
            "model_hash",
            f"made for another build of the model ({result.model_hash[:12]} != "
            f"{model.meta['hash'][:12]})",
            refresh="design",
        )
    if result.orbit_hash != orbit_hash(orbit):
        raise DesignFileError(
            where,
            "orbit_hash",
            f"made for another orbit ({result.orbit_hash[:12]} != {orbit_hash(orbit)[:12]})",
            refresh="design",
        )


def controller_from_result(
    result: SynthesisResult, orbit: ClosedLoopOrbit
) -> VirtualConstraintController:
    """The designed controller: ``orbit.controller`` with the stored ``xi`` per domain.

    Raises:
        InvalidInput: ``result`` is not a controller design.
        DesignFileError: ``result`` was made for another build of the model or orbit.
    """
    if result.kind != "controller":
        raise InvalidInput(f"{result.model}: a {result.kind} design holds no controller")
    _check_build(result, orbit)
    xi = {d: np.asarray(v, dtype=float) for d, v in result.parameters["xi"].items()}
    gains = result.parameters.get("gains")  # none stored: the orbit's gains
    return orbit.controller.with_parameters(
        xi=xi, gains=None if gains is None else np.asarray(gains, dtype=float)
    )


def observer_from_result(
    result: SynthesisResult,
    orbit: ClosedLoopOrbit,
    controller: VirtualConstraintController | None = None,
) -> Observer:
    """The designed observer, feeding ``controller`` (default the orbit's).

    Raises:
        InvalidInput: ``result`` is not an observer design.
        DesignFileError: ``result`` was made for another build of the model or orbit.
    """
    from synth.control.observer import MeasurementModel, Observer, ObserverGains

    if result.kind != "observer" or result.measurement is None:
        raise InvalidInput(f"{result.model}: a {result.kind} design holds no observer")
    _check_build(result, orbit)
    measurement = MeasurementModel(
        tuple(result.measurement["bodies"]), tuple(result.measurement["components"])
    )
    gains = ObserverGains(
        {d: np.asarray(v, dtype=float) for d, v in result.parameters["L0"].items()},
        {d: float(v) for d, v in result.parameters["eps"].items()},
    )
    return Observer(orbit.controller if controller is None else controller, measurement, gains)


def modulo_yaw_observer_from_result(
    result: SynthesisResult,
    orbit: ClosedLoopOrbit,
    controller: VirtualConstraintController,
    source: str = "<design>",
) -> Observer:
    """A stored observer designed modulo yaw, feeding the ``controller`` it was made for.

    Its nonlinear test walked that controller's loop; another controller would make the
    stored verdict say nothing.

    Raises:
        DesignFileError: Made for another build, orbit or controller (stale: ``synth
            design`` refreshes it).
    """
    from synth.design.event import controller_hash

    if result.notes.get("controller_hash") != controller_hash(controller):
        raise DesignFileError(
            source, "modulo_yaw_observers.notes.controller_hash", "made for another controller",
            "design",
        )  # fmt: skip
    return observer_from_result(result, orbit, controller)


def event_from_result(
    record: dict[str, Any],
    orbit: ClosedLoopOrbit,
    controller: VirtualConstraintController,
    source: str = "<design>",
) -> EventDesign:
    """The stored stride-level layer, on ``orbit`` and the continuous ``controller``.

    Raises:
        DesignFileError: The record is malformed, or was made on another orbit or another
            continuous controller (stale: ``synth design`` refreshes it).
    """
    from synth.design.event import EventDesign, controller_hash

    try:
        design = EventDesign.from_json(orbit.model, record)
    except InvalidInput as exc:
        raise DesignFileError(source, "event", str(exc)) from None
    if design.orbit_hash != orbit_hash(orbit):
        raise DesignFileError(source, "event.orbit_hash", "made for another orbit", "design")
    if design.controller_hash != controller_hash(controller):
        raise DesignFileError(
            source, "event.controller_hash", "made for another controller", "design"
        )
    return design


def stored_event(orbit: ClosedLoopOrbit, path: str | Path | None = None) -> EventDesign | None:
    """The stride-level layer of the stored design on ``orbit``, or ``None`` if it has none.

    Args:
        orbit: The orbit the design must have been made on.
        path: The design file; default :func:`design_path` of the orbit's model.

    Raises:
        DesignFileError: As :func:`stored_design`, and for a stale layer.
    """
    source = Path(path) if path is not None else design_path(orbit.model)
    if path is None and not source.is_file():
        return None
    result = load_result(source)
    if result.event is None:
        return None
    controller = (
        orbit.controller
        if result.controller is None
        else controller_from_result(result.controller, orbit)
    )
    return event_from_result(result.event, orbit, controller, str(source))


def design_path(model: GeneratedModel, *, write: bool = False) -> Path:
    """The design file ``design.json`` of a generated model, to read or to ``write``.

    :func:`synth.persistence.model_file`: the package's own folder in a source tree, the
    user data folder for an installed package.
    """
    return model_file(model.package_dir, "design.json", write=write)


def stored_design(
    orbit: ClosedLoopOrbit, path: str | Path | None = None
) -> tuple[VirtualConstraintController, Observer | None, str]:
    """The controller and observer of the stored design on ``orbit``.

    Args:
        orbit: The orbit the design must have been made on.
        path: The design file; default :func:`design_path` of the orbit's model.

    Returns:
        ``(controller, observer, source)``: the designed controller (the orbit's, xi0,
        if the file holds none or does not exist), the designed observer or ``None``,
        and a one-line description of where they came from.

    Raises:
        DesignFileError: The file is malformed, or stale (made for another build of the
            model or another orbit; ``refresh`` names ``synth design``).
    """
    source = Path(path) if path is not None else design_path(orbit.model)
    if path is None and not source.is_file():
        return orbit.controller, None, "xi0 (no design file)"
    result = load_result(source)
    controller = (
        orbit.controller
        if result.controller is None
        else controller_from_result(result.controller, orbit)
    )
    observer = (
        None
        if result.observer is None
        else observer_from_result(result.observer, orbit, controller)
    )
    parts = [k for k in ("controller", "observer") if getattr(result, k) is not None]
    return controller, observer, f"{source} ({' and '.join(parts)})"
