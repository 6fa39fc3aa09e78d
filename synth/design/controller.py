r"""Controller synthesis: the output matrices ``H`` of the virtual constraints (paper 5, 6.3).

Parameters ``xi = vec H`` of the first domain; the other domain follows by the left/right
maps (:func:`synth.analysis.sensitivity.controller_parameter_maps`). The true ``A11(xi)``
and its sensitivities come from one
:class:`~synth.analysis.linearization.OrbitLinearization`; every trial recomputes the
true Jacobian with its collocation error estimate (:class:`synth.design.tracking.Tracker`).

*Gauge*: ``H -> T H`` leaves the closed loop unchanged, so the BMI moves only
``Delta H`` orthogonal to the gauge orbit at the start, ``Delta H H^T = 0``
(:func:`gauge_fixed_basis`; ``m (n_q - m)`` of the ``m n_q`` entries of ``H``), and
``effective_parameters`` reports its size.

*Start*: ``H = B^T`` (xi0) or, with ``outputs``, xi0 with some rows measuring other
coordinates (:func:`structured_outputs`, e.g. torso pitch and roll held by the stance
hip), then optionally a screening by derivative-free searches on the true rho
(:func:`screen_outputs`).

*Modulo yaw* (Remark 9): H's yaw column is also held at zero, and the BMI runs on
``A11`` without its yaw row and column; *full-state* lets the yaw column vary and
stabilises all of ``A11``.

*Feedback sanity*: every step must keep the gauge-invariant feedback measure
(:mod:`synth.design.feedback`) within ``feedback_factor`` times its value at xi0, as a
linearized constraint of the step and as a rejection of any trial whose true measure
exceeds the cap; ``amplification_cap`` likewise rejects trials with a large entry of
``A11``.

*Methods* (one function each, recorded as the result's ``method``): the joint BMI
steps (:func:`synth.synthesis.iteration.iterate`, every accepted step certified with
``I <= W <= kappa I``); with ``method = "trace"`` BFGS on the trace-certified rate
``gamma_kappa`` (:mod:`synth.synthesis.trace`), smooth, whose ``W`` bounds the transient
by the same ``sqrt(kappa)``; with ``method = "bounded"`` BFGS on the true rho holding
``max_k ||A11^k||_2 <= sqrt(kappa)`` by an exact penalty (:mod:`synth.synthesis.nonsmooth`;
the true transient, not a certificate's bound, so it reaches a lower rho at the same
cap); or with ``method = "bfgs"`` the nonsmooth baseline, BFGS on the true rho, which
bounds no transient. The screening may precede any of them.

With one degree of underactuation ``H`` cannot change ``A11`` (every change of ``H``
recombines the same outputs, so the zero dynamics and ``A11`` are the gait's): when the
sensitivities vanish the synthesis does not iterate and reports "the gait sets
rho(A11) = ..." as its result (method ``"gait-fixed"``), and the observer synthesis runs
as usual.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg

from modelgen.runtime import GeneratedModel
from synth.analysis.linearization import OrbitLinearization
from synth.analysis.sensitivity import controller_parameter_maps, controller_sensitivity
from synth.design.feedback import feedback_constraint, feedback_measure
from synth.design.options import ControllerOptions
from synth.design.results import Method, SynthesisResult, eigenvalue_pairs, orbit_hash
from synth.design.tracking import (
    Point,
    Tracker,
    counted_objective,
    final_certificate,
    reduce_index,
    require_trace_kappa,
    transient_fields,
    yaw_index,
)
from synth.errors import SynthesisError
from synth.spectra import eigenvalues, spectral_radius
from synth.synthesis.bmi import (
    SENSITIVITY_RTOL,
    certified_weight,
    sensitivity_basis,
    transient_bound,
)
from synth.synthesis.iteration import IterationResult
from synth.synthesis.nonsmooth import (
    TRANSIENT_CAP_RTOL,
    TRANSIENT_HORIZON,
    TRANSIENT_PENALTY_WEIGHT,
    BFGSResult,
    bfgs_minimize,
    bounded_minimize,
    bounded_radius_gradient,
    radius_gradient,
)
from synth.synthesis.trace import trace_rate
from synth.threads import blas_limited

if TYPE_CHECKING:
    from synth.gaits.orbit import ClosedLoopOrbit

__all__ = [
    "SCREEN_XATOL",
    "SCREEN_FATOL",
    "SCREEN_FEEDBACK_PENALTY",
    "SCREEN_CAP_SLACK",
    "structured_outputs",
    "Screening",
    "screen_outputs",
    "gauge_fixed_basis",
    "regauged_outputs",
    "synthesize_controller",
]

FloatArray = np.ndarray
Progress = Callable[[str], None]

#: Screening (:func:`screen_outputs`): simplex steps stop below these changes of the
#: gauge-fixed parameters and of rho (a start is polished, not solved to round-off).
SCREEN_XATOL = 1e-4
SCREEN_FATOL = 1e-6
#: Penalty per unit of feedback ratio above the cap (rho units): any excess costs more
#: than the whole rho range the screening works in.
SCREEN_FEEDBACK_PENALTY = 10.0
#: End points of the screening may exceed a cap by this fraction (the penalties are zero
#: up to the cap, so the searches end on it or just past it).
SCREEN_CAP_SLACK = 0.01


def structured_outputs(
    model: GeneratedModel, domain: str, outputs: tuple[tuple[str, str], ...]
) -> dict[str, FloatArray]:
    """``xi`` of every domain: ``H = B^T`` with some rows replaced by coordinates.

    Row ``joint`` of ``domain``'s ``H`` measures ``coordinate`` instead, for every
    ``(joint, coordinate)`` of ``outputs`` (e.g. the stance hip holds the torso pitch);
    the other domains follow by the left/right mirror (:func:`synth.cycle.xi_for_cycle`).

    Raises:
        SynthesisError: An unknown actuated joint or coordinate (one line).
    """
    from synth.cycle import xi_for_cycle

    H = np.asarray(model.B, dtype=float).T.copy()
    for joint, coordinate in outputs:
        if joint not in model.actuated:
            raise SynthesisError(f"{model.name}: outputs: {joint!r} is not an actuated joint")
        if coordinate not in model.coordinates:
            raise SynthesisError(f"{model.name}: outputs: unknown coordinate {coordinate!r}")
        row = list(model.actuated).index(joint)
        H[row] = 0.0
        H[row, list(model.coordinates).index(coordinate)] = 1.0
    return xi_for_cycle(model, domain, H)


@dataclass(frozen=True)
class Screening:
    """What :func:`screen_outputs` did: its starts' end points and the best one.

    Attributes:
        radius_start: True rho at the unperturbed start.
        radius: True rho at the best end point. feedback: Its feedback ratio.
        theta: The best parameters ``(p,)``.
        runs: Per search ``(rho, feedback ratio, evaluations)`` at its end point.
        seconds: Wall time.
    """

    radius_start: float
    radius: float
    feedback: float
    theta: FloatArray
    runs: tuple[tuple[float, float, int], ...]
    seconds: float


def screen_outputs(
    radius: Callable[[FloatArray], float],
    feedback_ratio: Callable[[FloatArray], float],
    theta0: FloatArray,
    basis: FloatArray,
    cap: float,
    starts: int,
    evaluations: int,
    scale: float,
    seed: int,
    progress: Progress | None = None,
    amplification: Callable[[FloatArray], float] | None = None,
    amplification_cap: float = math.inf,
) -> Screening:
    """Derivative-free local searches (Nelder-Mead) of the true rho over ``theta0 + N phi``.

    The BMI iteration is local and its steps minimise a Lyapunov bound of the linear
    model, which moves slowly where several eigenvalues share the spectral radius (rho is
    not Lipschitz there). Nelder-Mead needs no derivatives and walks through those
    points, so a few seeded searches on the TRUE rho (each evaluation one
    :meth:`~synth.analysis.linearization.OrbitLinearization.state_jacobian`) choose the
    starting xi of the BMI. The feedback cap is a penalty
    (``SCREEN_FEEDBACK_PENALTY`` per unit of ratio above ``cap``), and only end points
    within the caps are kept.

    Args:
        radius: ``theta -> rho`` (inf where the loop is undefined, e.g. singular outputs).
        feedback_ratio: ``theta ->`` feedback measure over its reference.
        theta0: The start ``(p,)``.
        basis: Gauge-fixed directions ``N`` ``(p, r)``.
        cap: Largest feedback ratio allowed.
        starts: Searches (the first from ``theta0``, the others from perturbations).
        evaluations: Evaluations per search.
        scale: Standard deviation of the perturbations of ``phi``.
        seed: Seed of the perturbations.
        progress: Called with one line per search.
        amplification: ``theta ->`` a transient measure (e.g. ``max |A11|``), penalised
            by its relative excess over ``amplification_cap`` like the feedback.
        amplification_cap: Largest value of ``amplification`` kept.
    """
    from scipy.optimize import minimize

    start = time.perf_counter()
    r = basis.shape[1]
    rng = np.random.default_rng(seed)
    best = (math.inf, math.inf, theta0)

    def cost(phi: FloatArray) -> float:
        # the same penalties everywhere (Nelder-Mead compares values, and a start outside
        # a cap must see the way back inside as progress)
        theta = theta0 + basis @ phi
        value = radius(theta)
        if not math.isfinite(value):
            return 1e6
        value += SCREEN_FEEDBACK_PENALTY * max(0.0, feedback_ratio(theta) - cap)
        if amplification is not None:
            value += max(0.0, amplification(theta) / amplification_cap - 1.0)
        return value

    def within_caps(theta: FloatArray, ratio: float) -> bool:
        if ratio > cap * (1.0 + SCREEN_CAP_SLACK):
            return False
        if amplification is None:
            return True
        return amplification(theta) <= amplification_cap * (1.0 + SCREEN_CAP_SLACK)

    runs = []
    rho_start = radius(theta0)
    for k in range(starts):
        phi0 = np.zeros(r) if k == 0 else rng.normal(scale=scale, size=r)
        res = minimize(
            cost, phi0, method="Nelder-Mead",
            options={"maxfev": evaluations, "xatol": SCREEN_XATOL, "fatol": SCREEN_FATOL,
                     "adaptive": True},
        )  # fmt: skip
        theta = theta0 + basis @ res.x
        rho, ratio = radius(theta), feedback_ratio(theta)
        runs.append((rho, ratio, int(res.nfev)))
        if progress is not None:
            progress(
                f"controller screening {k}: rho {rho:.6g}, feedback {ratio:.3g}x, "
                f"{res.nfev} evaluations, {time.perf_counter() - start:.0f} s"
            )
        if within_caps(theta, ratio) and rho < best[0]:
            best = (rho, ratio, theta)
    if not math.isfinite(best[0]):
        best = (rho_start, feedback_ratio(theta0), theta0)
    return Screening(rho_start, best[0], best[1], best[2], tuple(runs), time.perf_counter() - start)


def gauge_fixed_basis(
    model: GeneratedModel,
    maps: Mapping[str, FloatArray],
    H: Mapping[str, FloatArray],
    zero_columns: tuple[int, ...] = (),
) -> FloatArray:
    """Orthonormal basis of the ``theta`` directions with ``Delta H_v H_v^T = 0`` for all v.

    ``H -> T H`` changes nothing: the gauge orbit through ``H`` has the tangent
    ``{X H}``, whose orthogonal complement (Frobenius) is ``{Delta H : Delta H H^T = 0}``:
    the rows of ``Delta H`` orthogonal to the row space of ``H``. This slice is transversal
    to the orbit for every ``H`` of full row rank, also when the actuated block ``H B``
    is singular (outputs such as torso angles, which ``Delta H B = 0`` cannot describe),
    and leaves ``m (n_q - m)`` directions. ``zero_columns``: coordinates whose column of
    ``Delta H_v`` is also held at zero (the yaw, modulo yaw).

    Args:
        model: The generated model.
        maps: The controller parameter maps ``vec H_v = Pi_v theta``.
        H: The current output matrix of each domain ``(n_u, n_q)``.
        zero_columns: Coordinates held fixed.
    """
    m, n_q = model.n_u, model.n_q
    rows = []
    for domain, Pi in maps.items():
        # vec(dH A) = (A^T (x) I_m) vec(dH) for column-major vec
        A = np.asarray(H[domain], dtype=float).T
        if zero_columns:
            A = np.hstack([A, np.eye(n_q)[:, list(zero_columns)]])
        rows.append(np.kron(A.T, np.eye(m)) @ Pi)
    return np.asarray(scipy.linalg.null_space(np.vstack(rows)))


def regauged_outputs(
    xi: Mapping[str, FloatArray], xi_start: Mapping[str, FloatArray], n_u: int
) -> dict[str, FloatArray]:
    """Each ``H_v`` replaced by ``T_v H_v`` with the row Gram ``H H^T`` of the start.

    ``H -> T H`` changes nothing (see :func:`gauge_fixed_basis`), but the slice
    ``H_start + Delta H`` reaches row spaces far from the start's only with large
    ``Delta H``, and a long BFGS run ends at entries of ``H`` large enough to make the
    closed loop stiff for the CVODES reference route.
    ``T_v = G_v^(1/2) (H_v H_v^T)^(-1/2)``, ``G_v`` the start's Gram, keeps the row
    space of ``H_v`` and restores the start's scale; for mirrored domains ``T``
    commutes with the mirror.

    Args:
        xi: ``vec H_v`` (column-major) of each domain, ``(n_u * n_q,)``.
        xi_start: The start's, same shapes.
        n_u: Rows of ``H``.
    """
    out = {}
    for domain, v in xi.items():
        H = np.asarray(v, dtype=float).reshape(n_u, -1, order="F")
        H0 = np.asarray(xi_start[domain], dtype=float).reshape(n_u, -1, order="F")
        gram = scipy.linalg.sqrtm(H0 @ H0.T).real
        T = gram @ np.linalg.inv(scipy.linalg.sqrtm(H @ H.T).real)
        out[domain] = (T @ H).reshape(-1, order="F")
    return out


class _ControllerProblem:
    """One controller synthesis on ``lin``: maps, gauge-fixed basis, start and caps.

    Built from the options (all checks of the start happen here); its methods are the
    callables of :func:`~synth.synthesis.iteration.iterate` and :func:`screen_outputs`.
    ``tracker.lin`` is the linearization in use (re-prepared by accepted steps).
    """

    def __init__(
        self, lin: OrbitLinearization, options: ControllerOptions, progress: Progress | None
    ) -> None:
        model = lin.model
        first = lin.domains[0]
        self.options = options
        self.maps = controller_parameter_maps(model, first)
        yaw = yaw_index(model, options.yaw_coordinate) if options.modulo_yaw else None
        dependent = lin.section.dependent
        if yaw is not None and yaw == dependent:
            raise SynthesisError(f"{model.name}: the yaw is the section's dependent coordinate")
        self.yaw = yaw
        #: The yaw's index among the section coordinates (``A11`` drops the dependent one).
        self.chart_yaw = None if yaw is None else lin.section.index(yaw)
        self.xi_start = (
            structured_outputs(model, first, options.outputs)
            if options.outputs
            else {domain: np.asarray(lin.controller.xi[domain]) for domain in lin.domains}
        )
        m, n_q = model.n_u, model.n_q
        H_start = {domain: v.reshape(m, n_q, order="F") for domain, v in self.xi_start.items()}
        if yaw is not None:
            worst = max(float(np.max(np.abs(H[:, yaw]))) for H in H_start.values())
            if worst > 0.0:
                raise SynthesisError(
                    f"{model.name}: modulo yaw needs H's yaw column zero at the start "
                    f"(max {worst:.3g})"
                )
        self.basis = gauge_fixed_basis(model, self.maps, H_start, () if yaw is None else (yaw,))
        # the feedback cap is relative to xi0 (H = B^T, the actuated joints), whatever the start
        xi0 = structured_outputs(model, first, ())
        self.feedback_reference = feedback_measure(lin, xi0)
        self.limit = options.feedback_factor * self.feedback_reference
        self.A_xi0 = self.reduce(lin.state_jacobian(xi0).A11)
        self.theta_start = np.linalg.lstsq(
            np.vstack([self.maps[domain] for domain in lin.domains]),
            np.concatenate([self.xi_start[domain] for domain in lin.domains]),
            rcond=None,
        )[0]
        #: The output gains ``[k0, k1]`` of the design (the linearization's).
        self.output_gains: list[float] = lin.controller.gains.tolist()
        self.tracker = Tracker(lin, "controller", self.evaluate, progress, self.feedback_reference)
        self._sensitivities: dict[bytes, FloatArray] = {}

    def regauged(self, theta: FloatArray) -> FloatArray:
        """``theta`` moved along the gauge orbit to the start's scale.

        Each domain's ``H`` as :func:`regauged_outputs` gives it; ``theta`` itself if the
        parameter maps cannot hold the result.
        """
        out = regauged_outputs(self.xi(theta), self.xi_start, self.tracker.lin.model.n_u)
        stacked = np.vstack([self.maps[domain] for domain in out])
        target = np.concatenate(list(out.values()))
        regauged = np.linalg.lstsq(stacked, target, rcond=None)[0]
        if np.linalg.norm(stacked @ regauged - target) > 1e-9 * np.linalg.norm(target):
            return theta  # the domains' T disagree with their mirror
        return regauged

    def reduce(self, A: FloatArray) -> FloatArray:
        """``A11`` (or its sensitivities) without the yaw, modulo yaw; else unchanged."""
        return reduce_index(A, self.chart_yaw)

    def xi(self, theta: FloatArray) -> dict[str, FloatArray]:
        """``xi`` of every domain at ``theta``."""
        return {domain: Pi @ theta for domain, Pi in self.maps.items()}

    def evaluate(self, lin: OrbitLinearization, theta: FloatArray) -> Point:
        """The true (reduced) ``A11`` at ``theta`` on ``lin``, with the feedback measure."""
        xi = self.xi(theta)
        jac = lin.state_jacobian(xi, estimate_error=True)
        A = self.reduce(jac.A11)
        return Point(
            A, spectral_radius(A), eigenvalues(A), jac.error_estimate, feedback_measure(lin, xi)
        )

    def screen(self, progress: Progress | None) -> Screening:
        """:func:`screen_outputs` from :attr:`theta_start` on the true ``A11``."""
        options = self.options
        last: dict[bytes, FloatArray | None] = {}  # the latest A11: radius, then amplification

        def screened_A(theta: FloatArray) -> FloatArray | None:
            key = theta.tobytes()
            if key not in last:
                last.clear()
                try:
                    last[key] = self.reduce(self.tracker.lin.state_jacobian(self.xi(theta)).A11)
                except (ValueError, np.linalg.LinAlgError):  # singular outputs on the orbit
                    last[key] = None
            return last[key]

        def radius(theta: FloatArray) -> float:
            A = screened_A(theta)
            return math.inf if A is None else spectral_radius(A)

        def amplification(theta: FloatArray) -> float:
            A = screened_A(theta)
            return math.inf if A is None else float(np.max(np.abs(A)))

        def feedback_ratio(theta: FloatArray) -> float:
            return feedback_measure(self.tracker.lin, self.xi(theta)) / self.feedback_reference

        cap = options.amplification_cap
        with blas_limited(1):
            return screen_outputs(
                radius, feedback_ratio, self.theta_start, self.basis, options.feedback_factor,
                options.screen_starts, options.screen_evaluations, options.screen_scale,
                options.seed, progress, None if cap is None else amplification, cap or math.inf,
            )  # fmt: skip

    def start_sensitivities(self, theta: FloatArray) -> FloatArray:
        """``dA11/dtheta`` at the BMI's start (full, not reduced), kept for its first step."""
        derivatives = controller_sensitivity(self.tracker.lin, self.xi(theta), self.maps)
        self._sensitivities[theta.tobytes()] = derivatives.derivatives
        return derivatives.derivatives

    def sensitivities(self, theta: FloatArray) -> FloatArray:
        """Reduced ``dA11/dtheta`` at ``theta`` (the start's from :meth:`start_sensitivities`)."""
        derivatives = self._sensitivities.pop(theta.tobytes(), None)
        if derivatives is None:
            derivatives = controller_sensitivity(
                self.tracker.lin, self.xi(theta), self.maps
            ).derivatives
        return self.reduce(derivatives)

    def accept(self, theta: FloatArray, A_true: FloatArray) -> tuple[bool, str]:
        """Reject trials over the feedback or amplification cap, then keep ``tol``."""
        feedback = self.tracker.point(theta).feedback
        assert feedback is not None
        if feedback > self.limit:
            ratio = feedback / self.feedback_reference
            return False, f"feedback {ratio:.3g}x > {self.options.feedback_factor:g}x"
        cap = self.options.amplification_cap
        if cap is not None and float(np.max(np.abs(A_true))) > cap:
            return False, f"max |A11| {float(np.max(np.abs(A_true))):.4g} > {cap:g}"
        # the step passed the radius tests: keep its true Jacobian within tol
        controller = self.tracker.lin.controller.with_parameters(xi=self.xi(theta))
        why = self.tracker.refine(theta, self.options.tol, controller, None)
        return not why, why

    def bfgs(self, theta0: FloatArray) -> tuple[BFGSResult, list[float]]:
        """BFGS over ``theta0 + N phi`` on the true rho (bounded or not) or a certified rate.

        The objective is the options' method: ``"bfgs"`` (the true rho, the nonsmooth
        baseline), ``"bounded"`` (rho with ``max_k ||A11^k||_2 <= sqrt(kappa)`` as an
        exact penalty, its weight raised until the cap holds:
        :func:`~synth.synthesis.nonsmooth.bounded_minimize`) or ``"trace"``
        (``gamma_kappa`` with ``options.kappa``). Each evaluation is the true (reduced)
        A11 and its sensitivities; a point over the feedback cap, or where the outputs
        are singular on the orbit, counts as ``inf`` (the line search then shortens the
        step).

        Returns:
            The result (``x`` is ``phi``) and the penalty weights used (bounded only).
        """
        basis, lin, kappa = self.basis, self.tracker.lin, self.options.kappa
        budget, method = self.options.bfgs_evaluations, self.options.method
        cap = math.sqrt(kappa)

        def objective(weight: float) -> Callable[[FloatArray], tuple[float, FloatArray]]:
            def evaluate(phi: FloatArray) -> tuple[float, FloatArray]:
                xi = self.xi(theta0 + basis @ phi)
                try:
                    if feedback_measure(lin, xi) > self.limit:
                        return math.inf, np.zeros(basis.shape[1])
                    sens = controller_sensitivity(lin, xi, self.maps)
                except (ValueError, np.linalg.LinAlgError):
                    return math.inf, np.zeros(basis.shape[1])
                A = self.reduce(sens.value)
                dA = np.tensordot(basis.T, self.reduce(sens.derivatives), axes=1)
                if method == "bfgs":
                    return radius_gradient(A, dA)
                if method == "bounded":
                    return bounded_radius_gradient(A, dA, cap, weight)
                rate = trace_rate(A, kappa, dA)
                return rate.rate, rate.gradient

            label = {
                "bfgs": "rho",
                "bounded": f"rho, transient <= {cap:.4g} (penalty weight {weight:g})",
                "trace": f"trace-certified rate (kappa {kappa:g})",
            }[method]
            progress = self.tracker.progress
            return counted_objective(evaluate, progress, f"controller BFGS on the {label}", budget)

        def transient(phi: FloatArray) -> float:
            A = self.tracker.point(theta0 + basis @ phi).A
            return transient_bound(A, max_power=TRANSIENT_HORIZON)[0]

        phi0, target = np.zeros(basis.shape[1]), self.options.target_radius
        with blas_limited(1):
            if method == "bounded":
                return bounded_minimize(
                    objective, transient, cap, phi0, max_evaluations=budget, target=target
                )
            found = bfgs_minimize(
                objective(TRANSIENT_PENALTY_WEIGHT), phi0, max_evaluations=budget, target=target
            )
            return found, []

    def constraint(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The linearized feedback cap of the step from ``theta``."""
        return feedback_constraint(self.tracker.lin, self.xi(theta), self.maps, self.limit)

    def run(self, theta0: FloatArray) -> IterationResult:
        """The BMI iteration from ``theta0``."""
        options = self.options
        return self.tracker.iterate(
            theta0, self.sensitivities, options.target_radius, options.max_iterations,
            trust_radius=options.trust_radius, min_trust_radius=options.min_trust_radius,
            kappa=options.kappa, basis=self.basis, linear_constraint=self.constraint,
            accept=self.accept, max_step_scale=options.max_step_scale,
        )  # fmt: skip


def _screening_notes(screening: Screening, options: ControllerOptions) -> dict[str, Any]:
    return {
        "starts": options.screen_starts,
        "evaluations_per_start": options.screen_evaluations,
        "scale": options.screen_scale,
        "seed": options.seed,
        "radius_start": screening.radius_start,
        "radius": screening.radius,
        "feedback": screening.feedback,
        "runs": [list(run) for run in screening.runs],
        "seconds": screening.seconds,
    }


@dataclass(frozen=True)
class _Start:
    """Where the method starts (after the screening, if any).

    Attributes:
        theta: The parameters ``(p,)``.
        point: The true (reduced) ``A11`` there.
        derivatives: Its sensitivities ``dA11/dtheta`` along all ``p`` parameters
            ``(p, n, n)`` (reduced).
        directions: The same along the gauge-fixed basis ``(r, n, n)``.
    """

    theta: FloatArray
    point: Point
    derivatives: FloatArray
    directions: FloatArray

    @property
    def sensitivity_size(self) -> float:
        """``max |dA11|`` along the gauge-fixed directions (0 without directions)."""
        return float(np.max(np.abs(self.directions))) if self.directions.size else 0.0

    def fixed_by_the_gait(self) -> bool:
        """``H`` cannot change ``A11``: its sensitivities vanish relative to ``||A11||_2``."""
        scale = max(1.0, float(np.linalg.norm(self.point.A, 2)))
        return self.sensitivity_size <= SENSITIVITY_RTOL * scale


@dataclass(frozen=True)
class _Outcome:
    """What one method found: the final parameters, their weight and the verdict.

    Attributes:
        method: The method, as the result records it.
        theta: The final parameters ``(p,)``.
        W: A weight certifying the final true ``A11`` with ``I <= W <= kappa I``.
        converged: Whether the method met the target.
        reason: Why it stopped (one line).
        approximations: The linear models of the accepted BMI steps (Theorem 2's
            vertices); empty for the other methods.
        notes: The method's own entries of the result's notes.
    """

    method: Method
    theta: FloatArray
    W: FloatArray
    converged: bool
    reason: str
    approximations: tuple[FloatArray, ...] = ()
    notes: Mapping[str, Any] = field(default_factory=dict)


def _gait_fixed(problem: _ControllerProblem, start: _Start) -> _Outcome:
    """The gait sets ``A11``: the start, unchanged, with its own fitted weight."""
    options, model = problem.options, problem.tracker.model
    W, _ = certified_weight(start.point.A, options.kappa)
    reason = (
        f"the gait sets rho(A11) = {start.point.radius:.6g}: dA11/dxi vanishes along all "
        f"{problem.basis.shape[1]} gauge-fixed directions (max |dA| = "
        f"{start.sensitivity_size:.1e}; {model.n_q - model.n_u} degree(s) of underactuation)"
    )
    converged = start.point.radius <= options.target_radius
    return _Outcome("gait-fixed", start.theta, W, converged, reason)


def _bmi(problem: _ControllerProblem, start: _Start) -> _Outcome:
    """The joint BMI steps from the start (:meth:`_ControllerProblem.run`)."""
    result = problem.run(start.theta)
    return _Outcome(
        "bmi", result.theta, result.W, result.converged, result.reason, result.approximations
    )


def _bfgs_family(problem: _ControllerProblem, start: _Start) -> _Outcome:
    """BFGS by ``options.method`` (``"trace"``, ``"bounded"`` or ``"bfgs"``) from the start.

    The final parameters are regauged to the start's scale (:func:`regauged_outputs`)
    and their true ``A11`` keeps ``tol`` on a mesh of its own closed loop (BFGS ran on
    the start's mesh). ``W``: the trace certificate, or the fitted weight of the final
    ``A11`` (:func:`~synth.synthesis.bmi.certified_weight`).

    Raises:
        InvalidInput: ``"trace"`` with ``kappa`` not above the dimension of ``A11``.
        SynthesisError: The final Jacobian cannot keep ``tol``.
    """
    options, tracker, model = problem.options, problem.tracker, problem.tracker.model
    method, kappa = options.method, options.kappa
    if method == "trace":
        require_trace_kappa(model.name, "controller", kappa, start.point.A)
    found, weights = problem.bfgs(start.theta)
    theta = problem.regauged(start.theta + problem.basis @ found.x)
    controller = tracker.lin.controller.with_parameters(xi=problem.xi(theta))
    why = tracker.refine(theta, options.tol, controller, None)
    if why:
        raise SynthesisError(f"{model.name}: the BFGS design's final Jacobian: {why}")
    A = tracker.point(theta).A
    if method == "trace":
        W = trace_rate(A, kappa).W
        reason = (
            f"BFGS on the trace-certified rate (kappa {kappa:g}): {found.reason}"
            f" (rate {found.value:.6g})"
        )
    else:
        W, _ = certified_weight(A, kappa)
        bounded = method == "bounded"
        cap = f" with max_k ||A11^k|| <= {math.sqrt(kappa):.4g}" if bounded else ""
        value = "objective" if bounded else "rho"
        reason = f"BFGS on the true rho{cap}: {found.reason} ({value} {found.value:.6g})"
        transient = transient_bound(A, max_power=TRANSIENT_HORIZON)[0]
        if bounded and transient > math.sqrt(kappa) * (1 + TRANSIENT_CAP_RTOL):
            reason += (
                f"; the cap is not held: max_k ||A11^k|| {transient:.4g} after penalty "
                f"weights {', '.join(f'{w:g}' for w in weights)}"
            )
    notes = {
        **({"penalty_weights": weights} if weights else {}),
        "evaluations": found.evaluations,
        "iterations": found.iterations,
        "history": list(found.history),
        "seconds": found.seconds,
    }
    converged = found.value <= options.target_radius
    return _Outcome(method, theta, W, converged, reason, notes={"bfgs": notes})


def _notes(
    problem: _ControllerProblem,
    start: _Start,
    outcome: _Outcome,
    screening: Screening | None,
    A_start: FloatArray,
    A_final: FloatArray,
) -> dict[str, Any]:
    """The result's diagnostics: the reference points, the caps, the method's entries.

    ``A_start`` and ``A_final`` are the true (reduced) ``A11`` of the initial and the
    final parameters.
    """
    options, tracker = problem.options, problem.tracker
    notes: dict[str, Any] = {
        "gauge_rank_all_directions": int(sensitivity_basis(start.derivatives).shape[1]),
        "feedback_cap_factor": options.feedback_factor,
        "feedback_reference": "xi0 (H = B^T)",
        "spectral_radius_xi0": spectral_radius(problem.A_xi0),
        "spectral_radius_bmi_start": start.point.radius,
        "amplification_cap": options.amplification_cap,
        "amplification_xi0": float(np.max(np.abs(problem.A_xi0))),
        "amplification_final": float(np.max(np.abs(A_final))),
        "outputs": [list(pair) for pair in options.outputs],
        "spectral_radius_start": spectral_radius(A_start),
        **outcome.notes,
    }
    if screening is not None:
        notes["screening"] = _screening_notes(screening, options)
        notes["bmi_start_parameters"] = {
            "xi": {domain: v.tolist() for domain, v in problem.xi(start.theta).items()}
        }
    if problem.chart_yaw is not None:
        from synth.analysis.structure import yaw_column_error

        A11 = tracker.lin.state_jacobian(problem.xi(outcome.theta)).A11
        notes["yaw_coordinate"] = options.yaw_coordinate
        notes["yaw_column_error"] = yaw_column_error(A11, problem.chart_yaw)
        notes["spectral_radius_full_state"] = spectral_radius(A11)
    return notes


def synthesize_controller(
    lin: OrbitLinearization,
    orbit: ClosedLoopOrbit,
    options: ControllerOptions = ControllerOptions(),
    progress: Progress | None = None,
) -> SynthesisResult:
    """Synthesis of ``xi`` for ``rho(A11) <= target`` by ``options.method`` (module docstring).

    The optional screening chooses the start; when ``dA11/dxi`` vanishes there the gait
    sets ``A11`` and no method runs (``method = "gait-fixed"``).

    Args:
        lin: The orbit's linearization (its controller is the starting xi).
        orbit: The orbit (for the result's hashes).
        options: :class:`~synth.design.options.ControllerOptions`.
        progress: Called with one line per iteration.

    Returns:
        The result; when ``dA11/dxi`` vanishes (one degree of underactuation) it holds the
        start unchanged, no iterations, and the reason "the gait sets rho(A11) = ...".

    Raises:
        BMIInfeasible: A BMI step is infeasible (one line naming the iteration and why).
        SynthesisError: The modulo-yaw start has a nonzero yaw column, or a step failed
            its numpy checks.
    """
    started = time.perf_counter()
    problem = _ControllerProblem(lin, options, progress)
    screening = problem.screen(progress) if options.screen_starts > 0 else None
    theta0 = problem.theta_start if screening is None else screening.theta
    derivatives = problem.reduce(problem.start_sensitivities(theta0))
    directions = np.tensordot(problem.basis.T, derivatives, axes=1)
    start = _Start(theta0, problem.tracker.point(theta0), derivatives, directions)
    rank = sensitivity_basis(directions).shape[1] if problem.basis.shape[1] else 0
    if start.fixed_by_the_gait():
        outcome = _gait_fixed(problem, start)
    elif options.method == "bmi":
        outcome = _bmi(problem, start)
    else:
        outcome = _bfgs_family(problem, start)
    seconds = {"synthesis": time.perf_counter() - started}
    return _result(problem, orbit, start, outcome, screening, rank, seconds)


def _result(
    problem: _ControllerProblem,
    orbit: ClosedLoopOrbit,
    start: _Start,
    outcome: _Outcome,
    screening: Screening | None,
    rank: int,
    seconds: dict[str, float],
) -> SynthesisResult:
    """The :class:`~synth.design.results.SynthesisResult` of ``outcome``."""
    options, tracker, model = problem.options, problem.tracker, problem.tracker.model
    final = tracker.point(outcome.theta)
    t0 = time.perf_counter()
    certificate = final_certificate(final.A, list(outcome.approximations), outcome.W)
    seconds["certificate"] = time.perf_counter() - t0
    # the initial radius and spectrum: one A11 of the initial parameters, whatever the
    # screening did (the method's start is in the notes)
    A_start = problem.reduce(tracker.lin.state_jacobian(problem.xi_start).A11)
    notes = _notes(problem, start, outcome, screening, A_start, final.A)
    gains = problem.output_gains

    def record(theta: FloatArray) -> dict[str, Any]:
        return {"xi": {d: v.tolist() for d, v in problem.xi(theta).items()}, "gains": gains}

    return SynthesisResult(
        kind="controller",
        model=model.name,
        model_hash=model.meta["hash"],
        orbit_hash=orbit_hash(orbit),
        modulo_yaw=options.modulo_yaw,
        measurement=None,
        parameters=record(outcome.theta),
        initial_parameters=record(problem.theta_start),
        parameter_count=int(start.theta.size),
        effective_parameters=int(problem.basis.shape[1]),
        sensitivity_rank=int(rank),
        gauge="Delta H H^T = 0 (orthogonal to the gauge orbit H -> T H at the start)"
        + (", yaw column of H held at zero" if problem.yaw is not None else ""),
        target_radius=options.target_radius,
        spectral_radius_initial=spectral_radius(A_start),
        spectral_radius_final=final.radius,
        spectral_radius_reference=float("nan"),
        eigenvalues_initial=eigenvalue_pairs(eigenvalues(A_start)),
        eigenvalues_final=eigenvalue_pairs(final.eigenvalues),
        converged=outcome.converged,
        reason=outcome.reason,
        iterations=tuple(tracker.records),
        method=outcome.method,
        feedback_initial=problem.feedback_reference,
        feedback_final=final.feedback,
        feedback_limit=problem.limit,
        certificate=certificate,
        **transient_fields(final.A, outcome.W, options.kappa),
        reprepares=tracker.reprepares,
        seconds=seconds,
        notes=notes,
    )
