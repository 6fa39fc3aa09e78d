r"""Observer synthesis: the gains ``L = L0 / eps`` of the full-order observer (paper 5, 6.4).

Parameters ``eta = (vec L0, eps)`` of the first domain; the other domain follows by the
left/right maps (:func:`synth.analysis.sensitivity.observer_parameter_maps`). The true
``A22(eta)`` and its sensitivities come from one
:class:`~synth.analysis.linearization.OrbitLinearization` prepared with the measurement
model; every trial recomputes the true Jacobian with its collocation error estimate
(:class:`synth.design.tracking.Tracker`).

*Gauge*: ``L = L0 / eps``, so eps and the scale of L0 are one direction; eps is held
fixed (the basis leaves out its coordinate).

*Seed and scaling*: the seed is a low-bandwidth high-gain observer
(:data:`~synth.design.options.SEED_BANDWIDTH`). Its gains span two orders of magnitude
(``2 w C+`` on the position rows, ``w^2 C+`` on the velocity rows), so the BMI works in
scaled coordinates ``eta = eta_0 + S phi``, with ``S`` each row's largest seed gain. A
trust region in ``phi`` is then a relative change of the gains. Each step is the
joint BMI step (:func:`synth.synthesis.bmi.bmi_step`), whose certified rate bounds the
spectral radius and, through ``kappa`` (:data:`~synth.design.options.OBSERVER_KAPPA`),
the peaking of the linearized estimation error. With ``method = "trace"`` BFGS on the
trace-certified rate of A22 (:mod:`synth.synthesis.trace`, the same ``kappa``) replaces
the BMI steps, in the same scaled coordinates.

*Gains moved* (``options.structure``): the per-channel high-gain family ``L0 = [C+
diag(a); C+ diag(b) + N B]`` (:func:`~synth.control.observer.high_gain_directions`: 2
zeta parameters, plus ``k zeta`` for the ``k`` velocities no output measures, e.g. the
yaw rate without yaw angles) or every entry of ``L0``. The family keeps each measured
channel's correction its own; the full ``L0`` reaches small rates with gains that fail
the nonlinear test (:data:`~synth.design.options.OBSERVER_STRUCTURES`).

*Modulo yaw* (Remark 9): without yaw angles (``options.yaw_measurements`` false; a yaw
rate or not) the yaw position is unobservable, A22's yaw column is ``e_yaw`` (Prop.
1.1) and the BMI runs on A22 without the yaw row and column.

*Nonlinear test*: a linear target alone does not make a good observer (peaking). After
the target is reached, :func:`estimation_error_test` walks the loop from the paper's
90 % velocity-estimate error (0.1x and 1.9x). If the robot falls within
``OBSERVER_TEST_STEPS`` steps or the estimation error has not fallen by
``OBSERVER_REDUCTION`` by the end of step 5, the iteration continues towards a target
``CONTINUATION_FACTOR`` times below the rate reached, within the iteration budget. If
the last test still fails, :func:`largest_passing_start` bisects for the largest
velocity-estimate error the final gains pass, and the result records it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis.linearization import OrbitLinearization
from synth.analysis.sensitivity import (
    observer_gains,
    observer_parameter_maps,
    observer_sensitivity,
)
from synth.control.observer import (
    PAPER_VELOCITY_ERROR,
    MeasurementModel,
    Observer,
    ObserverGains,
    high_gain_directions,
    high_gain_L0,
    velocity_error_start,
)
from synth.design.options import (
    OBSERVER_REDUCTION,
    OBSERVER_START_TOL,
    OBSERVER_TEST_STEPS,
    ObserverOptions,
)
from synth.design.results import SynthesisResult, eigenvalue_pairs, orbit_hash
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
from synth.errors import HybridSimulationError, SynthesisError
from synth.gaits.closed_loop import FRICTION
from synth.spectra import eigenvalues, spectral_radius
from synth.synthesis.bmi import certified_weight, sensitivity_basis
from synth.synthesis.iteration import IterationResult
from synth.synthesis.nonsmooth import BFGSResult, bfgs_minimize
from synth.synthesis.trace import trace_rate
from synth.threads import blas_limited

if TYPE_CHECKING:
    from synth.control.virtual_constraints import VirtualConstraintController
    from synth.gaits.orbit import ClosedLoopOrbit

__all__ = [
    "seed_observer_gains",
    "estimation_error_test",
    "largest_passing_start",
    "synthesize_observer",
]

FloatArray = np.ndarray
Progress = Callable[[str], None]


def seed_observer_gains(
    model: GeneratedModel,
    measurement: MeasurementModel,
    q: FloatArray,
    bandwidth: float,
    maps: Mapping[str, FloatArray],
) -> ObserverGains:
    """The seed: :func:`~synth.control.observer.high_gain_L0` at ``q``, ``eps = 1``.

    The first domain's gains, mirrored into the others by ``maps`` (the symmetric
    parameterization the synthesis moves). Unlike
    :func:`~synth.control.observer.high_gain_observer` it also seeds measurements that
    leave the yaw unobservable (no yaw angles): the yaw error is then not corrected, and
    its eigenvalue 1 is what "modulo yaw" removes.
    """
    L0 = high_gain_L0(measurement.directions(model, q), bandwidth, measurement.rate_channels)
    eta = np.concatenate([L0.ravel(order="F"), [1.0]])
    return observer_gains(eta, maps, model.n_x, measurement.size)


def estimation_error_test(
    model: GeneratedModel,
    observer: Observer,
    domain: str,
    x0: FloatArray,
    *,
    velocity_errors: tuple[float, ...] = (-PAPER_VELOCITY_ERROR, PAPER_VELOCITY_ERROR),
    steps: int = OBSERVER_TEST_STEPS,
    mu: float | None = FRICTION,
    yaw: int | None = None,
) -> dict[str, Any]:
    """The paper's velocity-estimate error test of ``observer`` in its loop, from ``x0``.

    For each ``velocity_error`` the walk starts at ``x0`` with the estimate
    ``x_hat(0) = (q0, (1 + velocity_error) dq0)``
    (:func:`~synth.control.observer.velocity_error_start`; the default pair starts from
    ``0.1 dq0`` and ``1.9 dq0``) and walks up to ``steps`` steps, the friction cone ``mu``
    enforced. It passes if every walk lasts ``steps`` steps and the estimation error
    ``max |x - x_hat|`` just before the impact of step 5, relative to its start, is at
    most ``OBSERVER_REDUCTION`` (:data:`~synth.design.options.OBSERVER_REDUCTION`: survived
    and converged); the reduction by the end of step 1 is reported.

    Args:
        model: The generated model.
        observer: The observer, feeding its controller.
        domain: The domain of the first step.
        x0: The plant's start ``(n_x,)`` (an orbit's start).
        velocity_errors: The starts' velocity-estimate errors (fractions).
        steps: Steps each walk must last.
        mu: Friction coefficient of the stance foot (``None``: unilateral contact only).
        yaw: A coordinate left out of the error (the yaw of an observer that measures
            no yaw: its error settles to a constant, Prop. 1.1).

    Also reported, not judged: ``error_step10``, the estimation error just before the
    impact of step 10 (rad, rad/s; not relative), and with ``yaw`` the drift of the yaw
    error between the ends of the middle and the last step, ``yaw_drift`` (rad): the
    yaw error settles at a constant when the rest converges.

    Returns:
        ``{"passed", "reduction_step1", "reduction_step5", "error_step10", "yaw_drift",
        "steps_walked", "required", "starts"}``: the worst values and the fewest steps
        over the starts, and per start ``{"velocity_error", "initial_error",
        "reduction_step1", "reduction_step5", "error_step10", "yaw_drift",
        "steps_walked", "failure"}`` (plain values; ``failure`` names the simulation
        error that ended the walk, else ``""``; a value not reached is NaN).
    """
    from synth.sim.hybrid import simulate_steps

    n = model.n_x
    keep = np.ones(n, dtype=bool)
    if yaw is not None:
        keep[yaw] = False  # as A22 modulo yaw: the yaw rate's error must still vanish
    x0 = np.asarray(x0, dtype=float)
    starts: list[dict[str, Any]] = []
    for velocity_error in velocity_errors:
        x_hat0 = velocity_error_start(x0, velocity_error)
        e0 = float(np.max(np.abs(x0 - x_hat0)[keep]))
        ends: list[float] = []
        yaw_errors: list[float] = []
        failure = ""
        walk = simulate_steps(
            model, observer, domain, np.concatenate([x0, x_hat0]), steps=steps, mu=mu
        )
        try:
            for rec in walk:
                e = rec.x_minus[:n] - rec.x_minus[n:]  # plant - estimate before the impact
                ends.append(float(np.max(np.abs(e[keep]))) / e0)
                yaw_errors.append(float("nan") if yaw is None else float(e[yaw]))
        except HybridSimulationError as exc:
            failure = " ".join(str(exc).split())
        whole = len(ends) == steps
        starts.append(
            {
                "velocity_error": velocity_error,
                "initial_error": e0,
                "reduction_step1": ends[0] if ends else float("nan"),
                "reduction_step5": ends[4] if len(ends) >= 5 else float("nan"),
                "error_step10": ends[9] * e0 if len(ends) >= 10 else float("nan"),
                "yaw_drift": abs(yaw_errors[-1] - yaw_errors[steps // 2 - 1])
                if whole and steps >= 2
                else float("nan"),
                "steps_walked": len(ends),
                "failure": failure,
            }
        )
    worst = {
        key: max((float(s[key]) for s in starts), key=lambda v: math.inf if math.isnan(v) else v)
        for key in ("reduction_step1", "reduction_step5", "error_step10", "yaw_drift")
    }
    walked = min(int(s["steps_walked"]) for s in starts)
    return {
        "passed": bool(walked == steps and worst["reduction_step5"] <= OBSERVER_REDUCTION),
        **worst,
        "steps_walked": walked,
        "required": {"reduction_step5": OBSERVER_REDUCTION, "steps": steps, "mu": mu},
        "starts": starts,
    }


def largest_passing_start(
    model: GeneratedModel,
    observer: Observer,
    domain: str,
    x0: FloatArray,
    *,
    upper: float = PAPER_VELOCITY_ERROR,
    tol: float = OBSERVER_START_TOL,
    steps: int = OBSERVER_TEST_STEPS,
    mu: float | None = FRICTION,
    yaw: int | None = None,
) -> dict[str, Any]:
    """The largest velocity-estimate error ``f <= upper`` whose test passes, by bisection.

    The test of ``f`` is :func:`estimation_error_test` from the starts ``-f`` and ``+f``
    (``(1 -+ f) dq0``; the other arguments as there). ``upper`` is tested first; if it
    fails, ``[0, upper]`` is bisected until the bracket is narrower than ``tol``. The
    bisection assumes that a larger error is never easier to pass; the bracket it
    returns is the evidence.

    Returns:
        ``{"velocity_error", "failing", "tests", "check"}``: the largest fraction seen to
        pass (0.0 if none did), the smallest seen to fail (``None`` if ``upper``
        passed), the number of tests, and the passing test at ``velocity_error``
        (``None`` if none passed).
    """

    def test(f: float) -> dict[str, Any]:
        return estimation_error_test(
            model, observer, domain, x0, velocity_errors=(-f, f), steps=steps, mu=mu, yaw=yaw
        )

    check = test(upper)
    if check["passed"]:
        return {"velocity_error": upper, "failing": None, "tests": 1, "check": check}
    passing, failing, tests, best = 0.0, upper, 1, None
    while failing - passing > tol:
        mid = 0.5 * (passing + failing)
        check = test(mid)
        tests += 1
        if check["passed"]:
            passing, best = mid, check
        else:
            failing = mid
    return {"velocity_error": passing, "failing": failing, "tests": tests, "check": best}


def _parameter_scales(L0: FloatArray) -> FloatArray:
    """``S`` of ``eta = eta_0 + S phi``: each row's largest seed gain, eps unscaled.

    A row the seed leaves at zero (a velocity no output measures, e.g. the yaw rate
    without yaw angles) takes the largest scale of its block (positions or velocities),
    so that a step of a given relative size moves it as much as the measured rows.
    ``vec L0`` is column-major: the row of entry ``k`` is ``k % n_x``.
    """
    rows = np.max(np.abs(L0), axis=1)
    n_q = rows.size // 2
    for block in (slice(0, n_q), slice(n_q, None)):
        part = rows[block]
        part[part == 0.0] = np.max(part) if np.any(part > 0.0) else 1.0
    return np.concatenate([np.tile(rows, L0.shape[1]), [1.0]])


class _ObserverProblem:
    """One observer synthesis on ``lin``: maps, seed, scaling ``S`` and the basis.

    Its methods are the callables of :func:`~synth.synthesis.iteration.iterate`;
    ``tracker.lin`` is the linearization in use (re-prepared by accepted steps).
    """

    def __init__(
        self,
        lin: OrbitLinearization,
        options: ObserverOptions,
        progress: Progress | None,
        gains0: ObserverGains | None,
    ) -> None:
        model = lin.model
        measurement = lin.measurement
        if measurement is None:
            raise SynthesisError(f"{model.name}: the linearization has no measurement model")
        first = lin.domains[0]
        self.options = options
        self.measurement = measurement
        self.n, self.zeta = model.n_x, measurement.size
        self.maps = observer_parameter_maps(model, measurement, first)
        if gains0 is None:
            gains0 = seed_observer_gains(
                model, measurement, lin.x0[: model.n_q], options.bandwidth, self.maps
            )
        self.gains0 = gains0
        self.yaw = None if options.yaw_measurements else yaw_index(model, options.yaw_coordinate)
        self.eta0 = observer_sensitivity(lin, gains0, self.maps).parameters
        self.S = _parameter_scales(gains0.L0[first])
        if options.structure == "channels":
            C = measurement.directions(model, lin.x0[: model.n_q])
            directions = high_gain_directions(C, self.n, measurement.rate_channels)
            columns = [np.append(d.ravel(order="F"), 0.0) for d in directions]
            self.basis = np.array(columns).T / self.S[:, None]
        else:  # every entry of L0; eps fixed: the gauge of L = L0 / eps
            self.basis = np.eye(self.eta0.size)[:, :-1]
        self.tracker = Tracker(lin, "observer", self.evaluate, progress)

    def gains(self, phi: FloatArray) -> ObserverGains:
        """The gains of every domain at ``phi`` (``eta = eta_0 + S phi``)."""
        return observer_gains(self.eta0 + self.S * phi, self.maps, self.n, self.zeta)

    def evaluate(self, lin: OrbitLinearization, phi: FloatArray) -> Point:
        """The true ``A22`` at ``phi`` on ``lin`` (without the yaw, modulo yaw)."""
        jac = lin.error_jacobian(self.gains(phi), estimate_error=True)
        A = reduce_index(jac.A22, self.yaw)
        return Point(A, spectral_radius(A), eigenvalues(A), jac.error_estimate, None)

    def sensitivities(self, phi: FloatArray) -> FloatArray:
        """``dA22/dphi``: the sensitivities to eta scaled by ``S``, reduced like ``A22``."""
        derivatives = observer_sensitivity(self.tracker.lin, self.gains(phi), self.maps)
        return reduce_index(self.S[:, None, None] * derivatives.derivatives, self.yaw)

    def accept(self, phi: FloatArray, _A: FloatArray) -> tuple[bool, str]:
        """Keep the accepted step's true Jacobian within ``tol`` (re-preparing if needed)."""
        why = self.tracker.refine(
            phi, self.options.tol, self.tracker.lin.controller, self.gains(phi)
        )
        return not why, why

    def run(self, phi: FloatArray, target: float, budget: int, r: float) -> IterationResult:
        """``budget`` BMI iterations from ``phi`` towards ``target``, trust radius ``r``."""
        options = self.options
        return self.tracker.iterate(
            phi, self.sensitivities, target, budget, trust_radius=r,
            min_trust_radius=options.min_trust_radius, kappa=options.kappa, basis=self.basis,
            accept=self.accept, max_step_scale=options.max_step_scale,
        )  # fmt: skip

    def bfgs(self, phi: FloatArray, target: float, budget: int) -> tuple[FloatArray, BFGSResult]:
        """BFGS on the trace-certified rate of A22 from ``phi``; ``(phi_final, result)``.

        Each evaluation is the true (reduced) A22 and its sensitivities; a point where
        the Jacobian cannot be computed counts as ``inf``.
        """
        basis, kappa = self.basis, self.options.kappa

        def evaluate(x: FloatArray) -> tuple[float, FloatArray]:
            at = phi + basis @ x
            try:
                A = reduce_index(self.tracker.lin.error_jacobian(self.gains(at)).A22, self.yaw)
                dA = np.tensordot(basis.T, self.sensitivities(at), axes=1)
            except (ValueError, np.linalg.LinAlgError):
                return math.inf, np.zeros(basis.shape[1])
            rate = trace_rate(A, kappa, dA)
            return rate.rate, rate.gradient

        label = f"observer BFGS on the trace-certified rate (kappa {kappa:g})"
        f = counted_objective(evaluate, self.tracker.progress, label, budget)
        with blas_limited(1):
            found = bfgs_minimize(
                f, np.zeros(basis.shape[1]), max_evaluations=budget, target=target
            )
        return phi + basis @ found.x, found

    def nonlinear_test(
        self, phi: FloatArray, target: float, controller: VirtualConstraintController
    ) -> dict[str, Any]:
        """:func:`estimation_error_test` of the observer at ``phi`` feeding ``controller``."""
        lin = self.tracker.lin
        observer = Observer(controller, self.measurement, self.gains(phi))
        check = estimation_error_test(lin.model, observer, lin.domains[0], lin.x0, yaw=self.yaw)
        check["linear_target"] = target
        check["spectral_radius"] = self.tracker.point(phi).radius
        check["iteration"] = self.tracker.iteration
        return check

    def largest_start(
        self, phi: FloatArray, controller: VirtualConstraintController
    ) -> dict[str, Any]:
        """:func:`largest_passing_start` of the observer at ``phi`` feeding ``controller``."""
        lin = self.tracker.lin
        observer = Observer(controller, self.measurement, self.gains(phi))
        return largest_passing_start(lin.model, observer, lin.domains[0], lin.x0, yaw=self.yaw)


def _start_label(start: Mapping[str, Any]) -> str:
    return f"{1 + start['velocity_error']:g}x"


def _report(progress: Progress | None, check: Mapping[str, Any]) -> None:
    if progress is None:
        return
    verdict = "passed" if check["passed"] else "failed"
    failures = "; ".join(s["failure"] for s in check["starts"] if s["failure"])
    progress(
        f"observer nonlinear test at rho {check['spectral_radius']:.3g}: error x"
        f"{check['reduction_step1']:.3g} after step 1, x{check['reduction_step5']:.3g} after "
        f"step 5, {check['steps_walked']}/{check['required']['steps']} steps walked "
        f"(starts {', '.join(_start_label(s) for s in check['starts'])}) "
        f"{verdict}" + (f" ({failures})" if failures else "")
    )


def synthesize_observer(
    lin: OrbitLinearization,
    orbit: ClosedLoopOrbit,
    options: ObserverOptions = ObserverOptions(),
    progress: Progress | None = None,
    gains0: ObserverGains | None = None,
    controller: VirtualConstraintController | None = None,
) -> SynthesisResult:
    """Iterative BMI synthesis of ``eta`` for ``rho(A22) <= target`` (module docstring).

    Args:
        lin: The orbit's linearization, prepared with ``options.measurement(model)``.
        orbit: The orbit (nonlinear test, hashes).
        options: :class:`~synth.design.options.ObserverOptions`.
        progress: Called with one line per iteration.
        gains0: Seed gains (default :func:`seed_observer_gains` at ``options.bandwidth``).
        controller: The controller of the nonlinear test's loop (default the
            linearization's; A22 does not depend on its output matrix, the walk does).

    Raises:
        BMIInfeasible: A BMI step is infeasible (one line naming the iteration and why).
        SynthesisError: No measurement model in ``lin``, or a failed numpy check.
    """
    start = time.perf_counter()
    model = lin.model
    problem = _ObserverProblem(lin, options, progress, gains0)
    tracker, basis = problem.tracker, problem.basis
    phi = np.zeros(problem.eta0.size)
    p0 = tracker.point(phi)
    dA0 = problem.sensitivities(phi)
    rank = sensitivity_basis(np.tensordot(basis.T, dA0, axes=1)).shape[1]
    target = options.target()
    r = options.trust_radius
    approximations: list[FloatArray] = []
    W = None
    checks: list[dict[str, Any]] = []
    reason = ""
    converged = False
    nonlinear_seconds = 0.0
    evaluations = 0  # of the trace method
    if options.method == "trace":
        require_trace_kappa(model.name, "observer", options.kappa, p0.A)
    while True:
        if options.method == "trace":
            budget = options.bfgs_evaluations - evaluations
            if budget <= 0:
                reason = reason or f"evaluation budget {options.bfgs_evaluations} spent"
                break
            phi, found = problem.bfgs(phi, target, budget)
            evaluations += found.evaluations
            W = trace_rate(tracker.point(phi).A, options.kappa).W
            reason = f"BFGS on the trace-certified rate (kappa {options.kappa:g}): {found.reason}"
            converged = found.value <= target
        else:
            budget = options.max_iterations - tracker.iteration
            if budget <= 0:
                reason = reason or f"iteration budget {options.max_iterations} spent"
                break
            result = problem.run(phi, target, budget, r)
            phi = result.theta
            approximations += list(result.approximations)
            W = result.W
            if result.history:
                r = result.history[-1].trust_radius
            reason = result.reason
            converged = result.converged
        if not converged or not options.nonlinear_check:
            break
        t0 = time.perf_counter()
        check = problem.nonlinear_test(phi, target, controller or lin.controller)
        nonlinear_seconds += time.perf_counter() - t0
        checks.append(check)
        _report(progress, check)
        if check["passed"]:
            break
        # below the rate reached: a target it already meets would re-test the same gains
        target = min(target, check["spectral_radius"]) * options.continuation_factor
        reason = f"nonlinear test failed at rho {check['spectral_radius']:.3g}; continuing"
    largest = None
    if checks and not checks[-1]["passed"]:  # the paper's start fails: which start passes?
        t0 = time.perf_counter()
        largest = problem.largest_start(phi, controller or lin.controller)
        nonlinear_seconds += time.perf_counter() - t0
        if progress is not None:
            progress(
                f"observer: largest velocity-estimate error that passes "
                f"{largest['velocity_error']:.3g} ({largest['tests']} tests; "
                f"{largest['failing']:.3g} fails)"
            )
    seconds = {"synthesis": time.perf_counter() - start - nonlinear_seconds}
    seconds["nonlinear"] = nonlinear_seconds
    final = tracker.point(phi)
    if W is None:  # no BMI run (an empty budget): the final A's own fitted weight
        W = certified_weight(final.A, options.kappa)[0]
    t0 = time.perf_counter()
    certificate = final_certificate(final.A, approximations, W)
    seconds["certificate"] = time.perf_counter() - t0
    nonlinear = checks[-1] if checks else None
    if nonlinear is not None:
        nonlinear = {**nonlinear, "attempts": len(checks), "largest_passing_start": largest}
    measurement = problem.measurement
    return SynthesisResult(
        kind="observer",
        model=model.name,
        model_hash=model.meta["hash"],
        orbit_hash=orbit_hash(orbit),
        modulo_yaw=problem.yaw is not None,
        measurement={
            "bodies": list(measurement.bodies),
            "components": list(measurement.components),
        },
        parameters=_gains_record(problem.gains(phi)),
        initial_parameters=_gains_record(problem.gains0),
        parameter_count=int(problem.eta0.size),
        effective_parameters=int(basis.shape[1]),
        sensitivity_rank=int(rank),
        gauge="eps held fixed (L = L0 / eps); BMI in eta = eta_0 + S phi, S the seed's row scales",
        target_radius=options.target(),
        spectral_radius_initial=p0.radius,
        spectral_radius_final=final.radius,
        spectral_radius_reference=float("nan"),
        eigenvalues_initial=eigenvalue_pairs(p0.eigenvalues),
        eigenvalues_final=eigenvalue_pairs(final.eigenvalues),
        converged=converged and final.radius <= options.target(),
        reason=reason,
        iterations=tuple(tracker.records),
        method=options.method,
        certificate=certificate,
        **transient_fields(final.A, W, options.kappa),
        nonlinear=nonlinear,
        reprepares=tracker.reprepares,
        seconds=seconds,
        notes={
            "evaluations": evaluations if options.method == "trace" else None,
            "nonlinear_attempts": checks,
            "final_linear_target": target,
            "yaw_coordinate": options.yaw_coordinate,
        },
    )


def _gains_record(gains: ObserverGains) -> dict[str, Any]:
    return {
        "L0": {domain: np.asarray(v).tolist() for domain, v in gains.L0.items()},
        "eps": {domain: float(v) for domain, v in gains.eps.items()},
    }
