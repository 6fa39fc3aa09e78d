"""The bookkeeping both syntheses share: true Jacobians, iteration records, re-preparation.

A synthesis moves parameters ``theta`` (the controller's ``xi``, the observer's scaled
``eta``). The BMI iteration (:func:`synth.synthesis.iteration.iterate`) asks for the
true Jacobian at every trial point, the synthesis asks for it again when it accepts or
records the step: :class:`Tracker` computes each :class:`Point` once, on the
linearization in use, and turns every :class:`~synth.synthesis.iteration.IterationRecord`
into a stored :class:`~synth.design.results.DesignIteration` (with the trial's
collocation error estimate, eigenvalues and feedback measure) and a progress line.

Every accepted step must keep the collocation error estimate of its true Jacobian within
the tolerance. When it does not, :meth:`Tracker.refine` prepares the linearization again
at the new parameters (the mesh adapts to the new closed loop) and recomputes the point;
later points use the new linearization.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis.linearization import OrbitLinearization
from synth.control.observer import ObserverGains
from synth.control.virtual_constraints import VirtualConstraintController
from synth.design.options import DESIGN_SOLVER_OPTIONS
from synth.design.results import CertificateRecord, DesignIteration, eigenvalue_pairs
from synth.errors import BMIInfeasible, IntegrationFailed, InvalidInput, SynthesisError
from synth.spectra import spectral_radius
from synth.synthesis.bmi import certified_rate, fit_lyapunov_W, transient_bound
from synth.synthesis.certificates import certify, lyapunov_rate
from synth.synthesis.iteration import IterationRecord, IterationResult, iterate
from synth.threads import blas_limited

__all__ = [
    "STORED_EIGENVALUES",
    "Point",
    "Tracker",
    "final_certificate",
    "transient_fields",
    "reduce_index",
    "yaw_index",
    "BFGS_PROGRESS_EVERY",
    "counted_objective",
    "require_trace_kappa",
]

FloatArray = np.ndarray
Progress = Callable[[str], None]
Objective = Callable[[FloatArray], tuple[float, FloatArray]]

#: The BFGS methods print a progress line every this many evaluations (each is one true
#: Jacobian with its sensitivities).
BFGS_PROGRESS_EVERY = 25


def counted_objective(
    f: Objective, progress: Progress | None, label: str, budget: int
) -> Objective:
    """``f`` that also prints ``label: evaluation i/budget, best v, t s`` now and then."""
    count, best, start = 0, math.inf, time.perf_counter()

    def wrapped(x: FloatArray) -> tuple[float, FloatArray]:
        nonlocal count, best
        value, gradient = f(x)
        count, best = count + 1, min(best, value)
        if progress is not None and (count % BFGS_PROGRESS_EVERY == 0 or count == 1):
            progress(
                f"{label}: evaluation {count}/{budget}, best {best:.6g}, "
                f"{time.perf_counter() - start:.1f} s"
            )
        return value, gradient

    return wrapped


def require_trace_kappa(model: str, part: str, kappa: float, A: FloatArray) -> None:
    """The trace method needs ``kappa > n`` (``tr W = kappa`` with ``W >= I``, ``n x n``).

    Raises:
        InvalidInput: One line naming the model, the part and the numbers.
    """
    n = int(np.shape(A)[0])
    if not kappa > n:
        name = "A11" if part == "controller" else "A22"
        raise InvalidInput(
            f"{model}: {part} kappa {kappa:g} must exceed the dimension {n} of {name} for "
            f"method 'trace' (tr W = kappa, W >= I)"
        )


#: Eigenvalues stored per iteration (largest moduli).
STORED_EIGENVALUES = 6


@dataclass(frozen=True)
class Point:
    """The true Jacobian at one parameter point and what the synthesis reads off it.

    Attributes:
        A: The Jacobian the BMI works on (``A11`` or ``A22``, reduced modulo yaw).
        radius: Its spectral radius.
        eigenvalues: Its eigenvalues, by decreasing modulus.
        error: Collocation error estimate of the Jacobian (relative).
        feedback: Controller: the feedback measure (:mod:`synth.design.feedback`) at the
            point; observer: ``None``.
    """

    A: FloatArray
    radius: float
    eigenvalues: FloatArray
    error: float
    feedback: float | None


Evaluate = Callable[[OrbitLinearization, FloatArray], Point]


class Tracker:
    """The linearization in use, the true Jacobians computed so far and the records.

    Args:
        lin: The linearization the synthesis starts on.
        kind: ``"controller"`` or ``"observer"`` (progress lines, errors).
        evaluate: ``(lin, theta) -> Point``: the true Jacobian at ``theta`` on ``lin``.
        progress: Called with one line per recorded iteration.
        feedback_scale: The records store each trial's feedback measure over this (the
            controller's reference measure); ``None``: no feedback stored.

    Attributes:
        lin: The linearization in use (replaced by :meth:`refine`).
        records: One :class:`~synth.design.results.DesignIteration` per BMI step.
        reprepares: How often :meth:`refine` prepared the linearization again.
        offset: Iterations of earlier :func:`~synth.synthesis.iteration.iterate` calls
            (the observer's continuations), added to the records' indices.
    """

    def __init__(
        self,
        lin: OrbitLinearization,
        kind: str,
        evaluate: Evaluate,
        progress: Progress | None = None,
        feedback_scale: float | None = None,
    ) -> None:
        self.lin = lin
        self.kind = kind
        self.progress = progress
        self.feedback_scale = feedback_scale
        self.records: list[DesignIteration] = []
        self.reprepares = 0
        self.offset = 0
        self._evaluate = evaluate
        self._points: dict[bytes, Point] = {}
        self._trial: FloatArray | None = None

    @property
    def model(self) -> GeneratedModel:
        """The model of the linearization."""
        return self.lin.model

    @property
    def iteration(self) -> int:
        """Iterations recorded so far."""
        return len(self.records)

    def point(self, theta: FloatArray) -> Point:
        """The true Jacobian at ``theta`` (computed once per linearization)."""
        key = theta.tobytes()
        if key not in self._points:
            self._points[key] = self._evaluate(self.lin, theta)
        return self._points[key]

    def jacobian(self, theta: FloatArray) -> FloatArray:
        """``A`` of :meth:`point`, remembering ``theta`` as the trial :meth:`on_step` records.

        The ``jacobian`` callable of :func:`~synth.synthesis.iteration.iterate`, which
        evaluates the start and then each trial just before reporting its step.
        """
        self._trial = theta.copy()
        return self.point(theta).A

    def on_step(self, rec: IterationRecord) -> None:
        """The ``progress`` callable of ``iterate``: :meth:`record` of the latest trial."""
        assert self._trial is not None, "iterate evaluates the start before any step"
        self.record(rec, self._trial)

    def record(self, rec: IterationRecord, theta: FloatArray) -> None:
        """Store ``rec`` of the trial ``theta`` and emit its progress line."""
        point = None if math.isnan(rec.radius) else self._points.get(theta.tobytes())
        feedback = None
        if point is not None and point.feedback is not None and self.feedback_scale:
            feedback = point.feedback / self.feedback_scale
        item = DesignIteration(
            iteration=self.offset + rec.iteration,
            accepted=rec.accepted,
            radius_before=rec.radius_before,
            radius=rec.radius,
            predicted_radius=rec.predicted_radius,
            rate_before=rec.rate_before,
            rate=rec.rate,
            predicted_rate=rec.predicted_rate,
            gamma=rec.gamma,
            transient_bound=rec.transient_bound,
            W_condition=rec.W_condition,
            lmi_margin=rec.lmi_margin,
            delta_norm=rec.delta_norm,
            trust_radius=rec.trust_radius,
            feedback=feedback,
            error_estimate=float("nan") if point is None else point.error,
            eigenvalues=[]
            if point is None
            else eigenvalue_pairs(point.eigenvalues[:STORED_EIGENVALUES]),
            why=rec.why,
            solves=rec.solves,
            seconds=rec.seconds,
            step_scale=rec.step_scale,
            evaluations=rec.evaluations,
        )
        self.records.append(item)
        if self.progress is not None:
            self.progress(item.line(self.kind))

    def refine(
        self,
        theta: FloatArray,
        tol: float,
        controller: VirtualConstraintController,
        gains: ObserverGains | None,
    ) -> str:
        """Prepare the linearization again at ``theta`` if its error estimate exceeds ``tol``.

        ``controller`` and ``gains`` are the closed loop at ``theta`` (the reference of
        the new mesh). Called only for trial steps that passed the radius tests (a
        rejected trial may be far off, where the nominal integration itself can fail).

        Returns:
            ``""``, or why the step must be rejected (one line).
        """
        if self.point(theta).error <= tol:
            return ""
        lin = self.lin
        try:
            self.lin = OrbitLinearization.prepare(
                lin.model, controller, lin.domains[0], lin.x0, lin.step_times,
                measurement=lin.measurement, gains=gains, tol=tol,
            )  # fmt: skip
        except IntegrationFailed as exc:
            return f"re-prepare failed ({' '.join(str(exc).split())[:120]})"
        self.reprepares += 1
        del self._points[theta.tobytes()]
        error = self.point(theta).error
        return "" if error <= tol else f"collocation error {error:.2g} > {tol:.0e} after re-prepare"

    def iterate(
        self,
        theta0: FloatArray,
        sensitivities: Callable[[FloatArray], FloatArray],
        target_radius: float,
        max_iterations: int,
        **options: Any,
    ) -> IterationResult:
        """:func:`~synth.synthesis.iteration.iterate` on this tracker's true Jacobians.

        Records every step (:meth:`on_step`, after the steps of earlier calls), runs on
        one BLAS thread with ``DESIGN_SOLVER_OPTIONS``, and turns an infeasible step into
        one line naming the model, the synthesis and the iteration (:meth:`infeasible`).
        ``options`` are the other keyword arguments of ``iterate``.

        Raises:
            BMIInfeasible: A BMI step is infeasible.
        """
        self.offset = self.iteration
        try:
            with blas_limited(1):
                return iterate(
                    theta0, self.jacobian, sensitivities, target_radius, max_iterations,
                    progress=self.on_step, solver_options=DESIGN_SOLVER_OPTIONS, **options,
                )  # fmt: skip
        except BMIInfeasible as exc:
            raise self.infeasible(exc) from None

    def infeasible(self, exc: Exception) -> BMIInfeasible:
        """``exc`` of a BMI step as one line naming the model, the synthesis and the iteration."""
        return BMIInfeasible(
            f"{self.model.name}: {self.kind} synthesis stopped at iteration {self.iteration}: "
            + " ".join(str(exc).split())
        )


def reduce_index(A: FloatArray, index: int | None) -> FloatArray:
    """``A`` (or a stack ``(..., n, n)``) without row and column ``index`` (``None``: ``A``)."""
    if index is None:
        return A
    return np.delete(np.delete(A, index, axis=-2), index, axis=-1)


def yaw_index(model: GeneratedModel, name: str) -> int:
    """Index of the yaw coordinate ``name`` in ``model.coordinates``.

    Raises:
        SynthesisError: The model has no such coordinate (one line).
    """
    if name not in model.coordinates:
        raise SynthesisError(
            f"{model.name}: no yaw coordinate {name!r} (coordinates {', '.join(model.coordinates)})"
        )
    return int(model.coordinates.index(name))


def final_certificate(
    A: FloatArray, approximations: list[FloatArray], W: FloatArray | None
) -> CertificateRecord | None:
    """The stored certificate of the final true Jacobian ``A``.

    With BMI steps: Theorem 2's hull LP over their linear models and the direct Lyapunov
    rate with the last ``W`` (:func:`synth.synthesis.certificates.certify`). Without
    (the start met the target): no hull, but the direct certificate still holds with a
    ``W`` fitted to ``A`` (Stein equation at a bound halfway between rho and 1), checked
    in numpy; ``None`` when ``rho(A) >= 1``.
    """
    if W is None or not approximations:
        rho = spectral_radius(A)
        if not rho < 1.0:
            return None
        W = fit_lyapunov_W(A, 0.5 * (rho + 1.0))
        rate = lyapunov_rate(A, W)
        eig_W = np.linalg.eigvalsh(W)
        return CertificateRecord(
            hull_feasible=False,
            hull_distance=float("nan"),
            lyapunov_rate=rate,
            common_certificate=False,
            stable=bool(rate < 1.0),
            W_condition=float(eig_W[-1] / eig_W[0]),
            vertices=0,
        )
    cert = certify(A, approximations, W)
    return CertificateRecord(
        hull_feasible=cert.in_hull,
        hull_distance=cert.hull_distance,
        lyapunov_rate=cert.lyapunov_rate,
        common_certificate=cert.common_certificate,
        stable=cert.stable,
        W_condition=cert.W_condition,
        vertices=len(approximations),
    )


def transient_fields(A: FloatArray, W: FloatArray, kappa: float) -> dict[str, Any]:
    """The :class:`~synth.design.results.SynthesisResult` fields of the final ``A``.

    ``kappa``; ``certified_rate`` of ``A`` with ``W``; ``transient_bound``, the direct
    ``max_k ||A^k||_2`` (inf when ``rho(A) >= 1``); ``W`` as nested lists.
    """
    bound = transient_bound(A)[0] if spectral_radius(A) < 1.0 else math.inf
    return {
        "kappa": float(kappa),
        "certified_rate": certified_rate(A, W),
        "transient_bound": bound,
        "W": np.asarray(W, dtype=float).tolist(),
    }
