r"""Controller and observer synthesis on a generated model (paper sections 5, 6.3-6.5).

This module connects the generic BMI engine (:func:`synth.synthesis.iteration.iterate`)
to a real orbit: the true Jacobians and sensitivities come from one
:class:`~synth.analysis.linearization.OrbitLinearization` (``A11(xi)``, ``A22(eta)``,
:mod:`synth.analysis.sensitivity`), and every iteration recomputes the true Jacobian at
the new parameters together with its collocation error estimate; when that estimate
exceeds the tolerance the mesh is prepared again at the new parameters.

**Controller** (:func:`synthesize_controller`). Parameters ``xi = vec H`` of the first
domain (the other domain follows by the left/right maps). *Gauge*: ``H -> T H`` leaves
the closed loop unchanged, so the BMI moves only ``Delta H`` orthogonal to the gauge
orbit at the start, ``Delta H H^T = 0`` (:func:`gauge_fixed_basis`; 18 of biped3d's 54
directions), and ``effective_parameters`` reports its size. *Start*: ``H = B^T`` (xi0)
or, with ``outputs``, xi0 with some rows measuring other coordinates
(:func:`structured_outputs`, e.g. torso pitch and roll held by the stance hip), then
optionally a screening by derivative-free searches on the true rho
(:func:`screen_outputs`).
*Modulo yaw* (Remark 9): H's yaw column is also held at zero (12 directions), and the
BMI runs on ``A11`` without its yaw row and column; *full-state* lets the yaw column vary
and stabilises all of ``A11``. *Feedback sanity*: the gauge-invariant measure is the
largest ``||du/dx||_2`` over the stage times of the orbit (``K = -(H G)^-1 H W`` of the
linearization, :func:`feedback_gains`). Every step must keep it within
``feedback_factor`` times its initial value. This holds in two ways: as a linearized
constraint of the step on the ``FEEDBACK_ROWS`` largest stage gains
(:func:`feedback_constraint`, with ``d sigma = u1^T dK v1`` and
``dK = -(H G)^-1 dH (W + G K)``), and as a rejection of any trial whose true measure
exceeds the cap (the ``accept`` callback).

**Observer** (:func:`synthesize_observer`). Parameters ``eta = (vec L0, eps)``.
*Gauge*: ``L = L0 / eps``, so eps and the scale of L0 are one direction; eps is held
fixed (the basis leaves out its coordinate). The seed is a low-bandwidth high-gain
observer (``SEED_BANDWIDTH``). Its gains span two orders of magnitude (``2 w C+`` on the
position rows, ``w^2 C+`` on the velocity rows), so the BMI works in scaled coordinates
``eta = eta_0 + S phi``, with ``S`` each row's largest seed gain. A trust region in
``phi`` is then a relative change of the gains. The steps run in the beta mode
(minimising a bound on the spectral radius). From a seed with rho in the hundreds this
reaches 1e-3 in about a dozen steps. The gamma mode saturates at ``gamma -> 1`` long
before. A linear target alone does not make a good observer. After the target is
reached, :func:`estimation_error_test` starts the observer with a 90 % error in every
velocity estimate. If the estimation error does not fall by ``OBSERVER_REDUCTION``
within the first step, the iteration continues towards a target
``CONTINUATION_FACTOR`` times lower, within the iteration budget.

**Certificates** (:func:`synth.synthesis.certificates.certify`): Theorem 2's hull LP over
the linear models of the accepted steps, and the direct Lyapunov rate of the final true
Jacobian with the last ``W``. The final spectral radius is re-verified by the CVODES
reference route (:mod:`synth.analysis.reference`).

An infeasible BMI step stops the synthesis with one line
(:class:`~synth.errors.BMIInfeasible`) naming the model, the synthesis, the iteration
and why; so does a controller synthesis whose sensitivities vanish (one degree of
underactuation: ``H`` cannot change ``A11``).

``synth design MODEL`` (:mod:`synth.cli`) runs both syntheses on the stored orbit with
the model's design settings (:mod:`synth.synthesis.settings`) and writes a
:mod:`synth.synthesis.results` file.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from synth.analysis.linearization import OrbitLinearization
from synth.analysis.sensitivity import (
    controller_parameter_maps,
    controller_sensitivity,
    observer_gains,
    observer_parameter_maps,
    observer_sensitivity,
)
from synth.control.observer import (
    EULER_COMPONENTS,
    IMU_BODIES,
    MeasurementModel,
    Observer,
    ObserverGains,
)
from synth.errors import BMIInfeasible, HybridSimulationError, IntegrationFailed, SynthesisError
from synth.spectra import eigenvalues, spectral_radius
from synth.synthesis.bmi import SENSITIVITY_RTOL, Mode, fit_lyapunov_W, sensitivity_basis
from synth.synthesis.certificates import certify, lyapunov_rate
from synth.synthesis.iteration import IterationRecord, IterationResult, iterate
from synth.synthesis.results import (
    CertificateRecord,
    DesignIteration,
    DesignResult,
    SynthesisResult,
    eigenvalue_pairs,
    orbit_hash,
)

__all__ = [
    "CONTROLLER_TARGET",
    "OBSERVER_TARGET",
    "OBSERVER_TARGET_NO_YAW",
    "FEEDBACK_GAIN_FACTOR",
    "FEEDBACK_ROWS",
    "FEEDBACK_LINEAR_MARGIN",
    "SEED_BANDWIDTH",
    "VELOCITY_ERROR",
    "OBSERVER_REDUCTION",
    "CONTINUATION_FACTOR",
    "DESIGN_COLLOCATION_TOL",
    "DESIGN_SOLVER_OPTIONS",
    "REFERENCE_RTOL",
    "ControllerOptions",
    "ObserverOptions",
    "feedback_gains",
    "feedback_measure",
    "feedback_constraint",
    "gauge_fixed_basis",
    "seed_observer_gains",
    "prepare_design",
    "structured_outputs",
    "screen_outputs",
    "Screening",
    "synthesize_controller",
    "synthesize_observer",
    "estimation_error_test",
    "stride_contraction",
    "reference_radius",
    "design",
]

FloatArray = np.ndarray
Progress = Callable[[str], None]

#: Issue 9's controller target for biped3d, full-state and modulo yaw.
CONTROLLER_TARGET = 0.6
#: Observer targets (issue 9): 15 IMU angles; without the yaw angles (reduced A22).
OBSERVER_TARGET = 1e-3
OBSERVER_TARGET_NO_YAW = 1e-2
#: The largest ``||du/dx||_2`` over the orbit may grow to this multiple of its initial
#: value. A descent on rho alone makes the decoupling matrix nearly singular: the gain
#: grew 47x on biped3d, and the first-order model was then off by 1e-2 at
#: ``||Delta|| = 1e-4``. Three times the 20 ms-settling feedback of xi_0 stays physical.
FEEDBACK_GAIN_FACTOR = 3.0
#: Stage gains entering the linearized feedback constraint (the largest ones). A fixed
#: count keeps one cached DPP problem; the accept check guards all the other stages.
FEEDBACK_ROWS = 16
#: The linearized constraint aims this fraction below the cap, so that the linearization
#: error of ``sigma_max`` seldom pushes a trial over it.
FEEDBACK_LINEAR_MARGIN = 0.02
#: Bandwidth (rad/s) of the unstable high-gain seed observer (rho(A22) = 394 on
#: biped3d's orbit before the yaw-free phase; 2.29 at 15 rad/s).
SEED_BANDWIDTH = 10.0
#: Initial velocity-estimate error of the nonlinear observer test (fraction), paper 6.4.
VELOCITY_ERROR = 0.9
#: The estimation error must fall by this factor within the first step (issue 9).
OBSERVER_REDUCTION = 1e-6
#: A failed nonlinear test continues the synthesis towards a target this much lower.
CONTINUATION_FACTOR = 0.1
#: Collocation tolerance of the design's linearization. At 1e-8 biped3d's A is within
#: 1.4e-9 of CVODES at 1e-12 (bench/poincare.py), far below the 1e-6 agreement the
#: reference check asks of the final spectral radius, at a third of the steps of 1e-10.
DESIGN_COLLOCATION_TOL = 1e-8
#: Clarabel options of the design's BMI steps. The engine rechecks the trust region
#: ``||Delta||^2 <= r^2`` to 1e-6 relative, and Clarabel's default-tightened 1e-7 gaps
#: missed that by up to 4e-6 on biped3d when the trust region was active. 1e-9 meets it,
#: at about one interior-point iteration more.
DESIGN_SOLVER_OPTIONS: Mapping[str, Any] = {
    "max_threads": 1,
    "tol_gap_abs": 1e-9,
    "tol_gap_rel": 1e-9,
    "tol_feas": 1e-9,
}
#: The final spectral radius must agree with the CVODES reference route to this
#: (relative): the collocation error bound (DESIGN_COLLOCATION_TOL) times the
#: eigenvalue condition of well-separated eigenvalues, with margin.
REFERENCE_RTOL = 1e-6
#: Eigenvalues stored per iteration (largest moduli).
STORED_EIGENVALUES = 6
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


@dataclass(frozen=True)
class ControllerOptions:
    """Options of :func:`synthesize_controller`.

    Attributes:
        target_radius: Stop when the true rho(A11) (reduced modulo yaw) is below this.
        max_iterations: BMI steps, accepted or rejected.
        trust_radius: Initial trust radius in xi (dimensionless entries of H).
        min_trust_radius: Stop when the trust radius falls below this.
        feedback_factor: Cap on the feedback measure relative to its initial value.
        modulo_yaw: Remark 9: H's yaw column held at zero, BMI on A11 without yaw.
        yaw_coordinate: Name of the yaw coordinate of the model.
        weight: ``w`` of the BMI cost.
        mode: BMI mode (``None``: beta until Schur, then gamma).
        rounds: Alternation rounds per BMI step.
        tol: Collocation tolerance the true Jacobian must keep.
        outputs: The starting output matrix: ``H = B^T`` (xi0, the actuated joints)
            with the rows of these joints of the first domain replaced by these
            coordinates, e.g. ``(("qRHS", "qx"), ("qRHF", "qy"))`` (the stance hip holds
            torso pitch and roll); mirrored into the other domain. Empty: the
            linearization's controller.
        screen_starts: Derivative-free local searches (:func:`screen_outputs`) before the
            BMI, from the start and from seeded perturbations of it; 0: none.
        screen_evaluations: True-Jacobian evaluations per screening search.
        screen_scale: Standard deviation of the perturbations (entries of H).
        seed: Seed of the perturbations.
        amplification_cap: Largest entry of ``A11`` allowed (``None``: no cap): the
            largest one-stride response of a section coordinate to a unit post-impact
            perturbation of another. rho bounds the decay, not this transient; on
            biped3d a screened xi with rho 0.207 had entries of 2254 (a roll perturbation
            into the swing-knee rate) and lost contact from 1e-3 off the orbit.
    """

    target_radius: float = CONTROLLER_TARGET
    max_iterations: int = 80
    trust_radius: float = 0.5
    min_trust_radius: float = 1e-6
    feedback_factor: float = FEEDBACK_GAIN_FACTOR
    modulo_yaw: bool = False
    yaw_coordinate: str = "qz"
    weight: float = 10.0
    mode: Mode | None = None
    rounds: int = 4
    tol: float = DESIGN_COLLOCATION_TOL
    outputs: tuple[tuple[str, str], ...] = ()
    screen_starts: int = 0
    screen_evaluations: int = 1000
    screen_scale: float = 1.0
    seed: int = 0
    amplification_cap: float | None = None


@dataclass(frozen=True)
class ObserverOptions:
    """Options of :func:`synthesize_observer`.

    Attributes:
        target_radius: Linear target; default ``OBSERVER_TARGET`` with yaw measurements,
            ``OBSERVER_TARGET_NO_YAW`` without (then on A22 without yaw).
        yaw_measurements: Measure the yaw of every IMU body.
        bodies: The IMU bodies (default ``IMU_BODIES``, else every body of the model).
        components: The angles each body reports (default yaw, roll and pitch, or roll
            and pitch without yaw measurements; e.g. ``("pitch",)`` for a planar model).
        bandwidth: Bandwidth of the seed, rad/s.
        max_iterations: BMI steps in all (continuations included).
        trust_radius: Initial trust radius in the scaled coordinates ``phi``.
        min_trust_radius: Stop when the trust radius falls below this.
        weight: ``w`` of the BMI cost.
        mode: BMI mode (default beta: see the module docstring).
        rounds: Alternation rounds per BMI step.
        nonlinear_check: Run :func:`estimation_error_test` and continue until it passes.
        continuation_factor: Target reduction per continuation.
        yaw_coordinate: Name of the yaw coordinate.
        tol: Collocation tolerance the true Jacobian must keep.
    """

    target_radius: float | None = None
    yaw_measurements: bool = True
    bodies: tuple[str, ...] | None = None
    components: tuple[str, ...] | None = None
    bandwidth: float = SEED_BANDWIDTH
    max_iterations: int = 19
    trust_radius: float = 1.0
    min_trust_radius: float = 1e-6
    weight: float = 10.0
    mode: Mode | None = "beta"
    rounds: int = 2
    nonlinear_check: bool = True
    continuation_factor: float = CONTINUATION_FACTOR
    yaw_coordinate: str = "qz"
    tol: float = DESIGN_COLLOCATION_TOL

    def target(self) -> float:
        """The linear target in effect."""
        if self.target_radius is not None:
            return self.target_radius
        return OBSERVER_TARGET if self.yaw_measurements else OBSERVER_TARGET_NO_YAW

    def measurement(self, model: Any) -> MeasurementModel:
        """The measurement model: yaw (optionally), roll and pitch of the IMU bodies."""
        bodies = self.bodies
        if bodies is None:
            bodies = IMU_BODIES if set(IMU_BODIES) <= set(model.bodies) else tuple(model.bodies)
        components = self.components
        if components is None:
            components = EULER_COMPONENTS if self.yaw_measurements else ("roll", "pitch")
        return MeasurementModel(tuple(bodies), tuple(components))


# ---------------------------------------------------------------- feedback measure
def _stage_gains(lin: OrbitLinearization, xi: Mapping[str, FloatArray] | None) -> list[dict]:
    """Per domain: ``K``, ``E = (H G)^-1``, ``V = W + G K`` and the SVD of K per stage."""
    out = []
    for tab in lin.tables:
        H = lin.H(xi, tab.domain)
        assert H is not None
        E = np.linalg.inv(H @ tab.G)
        K = -E @ (H @ tab.W)
        U, s, Vt = np.linalg.svd(K, full_matrices=False)
        out.append({"domain": tab.domain, "table": tab, "E": E, "K": K, "U": U, "s": s, "Vt": Vt})
    return out


def feedback_gains(
    lin: OrbitLinearization, xi: Mapping[str, FloatArray] | None = None
) -> dict[str, FloatArray]:
    """``||du/dx||_2`` at every stage time of every domain, ``(N, s)`` per domain.

    ``du/dx = K = -(H G)^-1 H W`` of the virtual-constraint feedback on the orbit
    (:mod:`synth.analysis.linearization`). Gauge invariant: ``H -> T H`` leaves ``K``
    unchanged. Units: N m/rad and N m s/rad mixed.
    """
    return {g["domain"]: g["s"][..., 0] for g in _stage_gains(lin, xi)}


def feedback_measure(lin: OrbitLinearization, xi: Mapping[str, FloatArray] | None = None) -> float:
    """The largest ``||du/dx||_2`` over the orbit (:func:`feedback_gains`)."""
    return max(float(np.max(v)) for v in feedback_gains(lin, xi).values())


def feedback_constraint(
    lin: OrbitLinearization,
    xi: Mapping[str, FloatArray],
    maps: Mapping[str, FloatArray],
    limit: float,
    rows: int = FEEDBACK_ROWS,
    margin: float = FEEDBACK_LINEAR_MARGIN,
) -> tuple[FloatArray, FloatArray]:
    """Linearized ``sigma_max(K_k) <= (1 - margin) limit`` on the ``rows`` largest stages.

    Returns ``(G, h)`` with ``G @ Delta <= h`` over the parameters ``theta`` of ``maps``.
    ``G[k] = d sigma_max(K_k)/d theta`` (``u1^T dK v1``), and
    ``h[k] = max((1 - margin) limit - sigma_k, 0)``, so ``Delta = 0`` stays feasible.
    """
    stages = _stage_gains(lin, xi)
    m, n_q = lin.model.n_u, lin.model.n_q
    flat = [
        (float(s), v, idx)
        for v, g in enumerate(stages)
        for idx, s in np.ndenumerate(g["s"][..., 0])
    ]
    flat.sort(key=lambda item: -item[0])
    n_theta = next(iter(maps.values())).shape[1]
    G = np.zeros((rows, n_theta))
    h = np.zeros(rows)
    for k, (sigma, v, idx) in enumerate(flat[:rows]):
        g = stages[v]
        tab = g["table"]
        u1 = g["U"][idx][:, 0]
        v1 = g["Vt"][idx][0]
        a = g["E"][idx].T @ u1  # (m,)
        b = (tab.W[idx] + tab.G[idx] @ g["K"][idx]) @ v1  # (n_q,)
        grad_H = -np.outer(a, b)  # d sigma / d H  (m, n_q)
        G[k] = maps[g["domain"]].T @ grad_H.ravel(order="F")
        h[k] = max((1.0 - margin) * limit - sigma, 0.0)
    assert m * n_q == maps[stages[0]["domain"]].shape[0]
    return G, h


def structured_outputs(
    model: Any, outputs: tuple[tuple[str, str], ...], domain: str
) -> dict[str, FloatArray]:
    """``xi`` of every domain: ``H = B^T`` with some rows replaced by coordinates.

    Row ``joint`` of the first domain's ``H`` measures ``coordinate`` instead (e.g. the
    stance hip holds the torso pitch); the other domains follow by the left/right mirror
    (:func:`synth.cycle.xi_for_cycle`).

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
    starting xi of the BMI: issue 9's "initial xi" lever. The feedback cap is a penalty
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
    model: Any,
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
    for d, Pi in maps.items():
        # vec(dH A) = (A^T (x) I_m) vec(dH) for column-major vec
        A = np.asarray(H[d], dtype=float).T
        if zero_columns:
            A = np.hstack([A, np.eye(n_q)[:, list(zero_columns)]])
        rows.append(np.kron(A.T, np.eye(m)) @ Pi)
    return np.asarray(scipy.linalg.null_space(np.vstack(rows)))


# ---------------------------------------------------------------- workspace
@dataclass
class _Point:
    A: FloatArray
    radius: float
    eigenvalues: FloatArray
    error: float
    feedback: float | None


class _Tracker:
    """The linearization in use, the true Jacobians computed so far and the records."""

    def __init__(self, lin: OrbitLinearization, kind: str, progress: Progress | None) -> None:
        self.lin = lin
        self.kind = kind
        self.progress = progress
        self.points: dict[bytes, _Point] = {}
        self.records: list[DesignIteration] = []
        self.reprepares = 0
        self.offset = 0  # iterations of earlier iterate() calls (observer continuations)

    def record(self, rec: IterationRecord, theta: FloatArray, feedback_scale: float | None) -> None:
        point = None if math.isnan(rec.radius) else self.points.get(theta.tobytes())
        feedback = None
        if point is not None and point.feedback is not None and feedback_scale:
            feedback = point.feedback / feedback_scale
        level = rec.gamma if rec.gamma is not None else rec.beta
        item = DesignIteration(
            iteration=self.offset + rec.iteration,
            accepted=rec.accepted,
            radius_before=rec.radius_before,
            radius=rec.radius,
            predicted_radius=rec.predicted_radius,
            mode=rec.mode,
            level=float("nan") if level is None else float(level),
            delta_bound=rec.delta_bound,
            delta_norm=rec.delta_norm,
            trust_radius=rec.trust_radius,
            feedback=feedback,
            error_estimate=float("nan") if point is None else point.error,
            eigenvalues=[]
            if point is None
            else eigenvalue_pairs(point.eigenvalues[:STORED_EIGENVALUES]),
            why=rec.why,
            seconds=rec.seconds,
        )
        self.records.append(item)
        if self.progress is not None:
            self.progress(item.line(self.kind))

    @property
    def iteration(self) -> int:
        return len(self.records)

    def refine(
        self,
        theta: FloatArray,
        tol: float,
        evaluate: Callable[[FloatArray], _Point],
        controller: Any,
        gains: ObserverGains | None,
    ) -> str:
        """Re-prepare the mesh at ``theta`` if its error estimate exceeds ``tol``.

        Called only for trial steps that passed the radius tests (a rejected trial may
        be far off, where the nominal integration itself can fail). Returns ``""`` or
        why the step must be rejected.
        """
        key = theta.tobytes()
        if evaluate(theta).error <= tol:
            return ""
        lin = self.lin
        try:
            self.lin = prepare_design(
                lin.model, controller, lin.domains[0], lin.x0, lin.step_times,
                measurement=lin.measurement, gains=gains, tol=tol,
            )  # fmt: skip
        except IntegrationFailed as exc:
            return f"re-prepare failed ({' '.join(str(exc).split())[:120]})"
        self.reprepares += 1
        del self.points[key]
        error = evaluate(theta).error
        return "" if error <= tol else f"collocation error {error:.2g} > {tol:.0e} after re-prepare"


def _reduce(A: FloatArray, index: int | None) -> FloatArray:
    if index is None:
        return A
    return np.delete(np.delete(A, index, axis=-2), index, axis=-1)


def _yaw_index(model: Any, name: str) -> int:
    if name not in model.coordinates:
        raise SynthesisError(
            f"{model.name}: no yaw coordinate {name!r} (coordinates {', '.join(model.coordinates)})"
        )
    return int(model.coordinates.index(name))


def _certificate(result_A: FloatArray, approximations: list, W: FloatArray | None) -> Any:
    if W is None or not approximations:
        # no BMI step was taken (the start met the target): no hull, but the direct
        # Lyapunov certificate still holds with a W fitted to the true A (Stein equation
        # at a bound halfway between rho and 1), checked in numpy
        rho = spectral_radius(result_A)
        if not rho < 1.0:
            return None
        W = fit_lyapunov_W(result_A, 0.5 * (rho + 1.0))
        rate = lyapunov_rate(result_A, W)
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
    cert = certify(result_A, approximations, W)
    return CertificateRecord(
        hull_feasible=cert.in_hull,
        hull_distance=cert.hull_distance,
        lyapunov_rate=cert.lyapunov_rate,
        common_certificate=cert.common_certificate,
        stable=cert.stable,
        W_condition=cert.W_condition,
        vertices=len(approximations),
    )


def _infeasible(model: Any, kind: str, tracker: _Tracker, exc: Exception) -> BMIInfeasible:
    return BMIInfeasible(
        f"{model.name}: {kind} synthesis stopped at iteration {tracker.iteration}: "
        + " ".join(str(exc).split())
    )


def prepare_design(
    model: Any,
    controller: Any,
    domain: str,
    x0: FloatArray,
    step_times: Any,
    measurement: MeasurementModel | None = None,
    gains: ObserverGains | None = None,
    tol: float = DESIGN_COLLOCATION_TOL,
) -> OrbitLinearization:
    """The orbit's linearization for a design (:meth:`OrbitLinearization.prepare` at ``tol``)."""
    return OrbitLinearization.prepare(
        model, controller, domain, x0, step_times, measurement=measurement, gains=gains, tol=tol
    )


# ---------------------------------------------------------------- controller
def synthesize_controller(
    lin: OrbitLinearization,
    orbit: Any,
    options: ControllerOptions = ControllerOptions(),
    progress: Progress | None = None,
) -> SynthesisResult:
    """Iterative BMI synthesis of ``xi`` for ``rho(A11) <= target`` (module docstring).

    Args:
        lin: The orbit's linearization (its controller is the starting xi).
        orbit: The ``ClosedLoopOrbit`` (for the result's hashes).
        options: :class:`ControllerOptions`.
        progress: Called with one line per iteration.

    Raises:
        BMIInfeasible: The sensitivities vanish, or a BMI step is infeasible (one line
            naming the iteration and why).
        SynthesisError: The modulo-yaw start has a nonzero yaw column, or a step failed
            its numpy checks.
    """
    start = time.perf_counter()
    model = lin.model
    kind = "controller"
    maps = controller_parameter_maps(model, lin.domains[0])
    yaw = _yaw_index(model, options.yaw_coordinate) if options.modulo_yaw else None
    dependent = lin.section.dependent
    if yaw is not None and yaw == dependent:
        raise SynthesisError(f"{model.name}: the yaw is the section's dependent coordinate")
    chart_yaw = None if yaw is None else (yaw if yaw < dependent else yaw - 1)
    xi_start = (
        structured_outputs(model, options.outputs, lin.domains[0])
        if options.outputs
        else {d: np.asarray(lin.controller.xi[d]) for d in lin.domains}
    )
    m, n_q = model.n_u, model.n_q
    H_start = {d: v.reshape(m, n_q, order="F") for d, v in xi_start.items()}
    if yaw is not None:
        worst = max(float(np.max(np.abs(H[:, yaw]))) for H in H_start.values())
        if worst > 0.0:
            raise SynthesisError(
                f"{model.name}: modulo yaw needs H's yaw column zero at the start (max {worst:.3g})"
            )
    basis = gauge_fixed_basis(model, maps, H_start, () if yaw is None else (yaw,))
    tracker = _Tracker(lin, kind, progress)

    def xi_of(theta: FloatArray) -> dict[str, FloatArray]:
        return {d: maps[d] @ theta for d in maps}

    # the feedback cap is relative to xi0 (H = B^T, the actuated joints), whatever the start
    xi0 = structured_outputs(model, (), lin.domains[0])
    fb_xi0 = feedback_measure(lin, xi0)
    A_xi0 = _reduce(lin.state_jacobian(xi0).A11, chart_yaw)
    xi0_radius = spectral_radius(A_xi0)

    def evaluate(theta: FloatArray) -> _Point:
        key = theta.tobytes()
        if key not in tracker.points:
            xi = xi_of(theta)
            jac = tracker.lin.state_jacobian(xi, estimate_error=True)
            A = _reduce(jac.A11, chart_yaw)
            tracker.points[key] = _Point(
                A, spectral_radius(A), eigenvalues(A), jac.error_estimate,
                feedback_measure(tracker.lin, xi),
            )  # fmt: skip
        return tracker.points[key]

    def refine(theta: FloatArray) -> str:
        # the step passed the radius tests: keep its true Jacobian within tol
        controller = tracker.lin.controller.with_parameters(xi=xi_of(theta))
        return tracker.refine(theta, options.tol, evaluate, controller, None)

    theta_start = np.linalg.lstsq(
        np.vstack([maps[d] for d in lin.domains]),
        np.concatenate([xi_start[d] for d in lin.domains]),
        rcond=None,
    )[0]
    screening = None
    theta0 = theta_start
    if options.screen_starts > 0:
        last: dict[bytes, FloatArray | None] = {}  # the latest A11: radius, then amplification

        def screened_A(theta: FloatArray) -> FloatArray | None:
            key = theta.tobytes()
            if key not in last:
                last.clear()
                try:
                    last[key] = _reduce(tracker.lin.state_jacobian(xi_of(theta)).A11, chart_yaw)
                except (ValueError, np.linalg.LinAlgError):  # singular outputs on the orbit
                    last[key] = None
            return last[key]

        def amplification_of(theta: FloatArray) -> float:
            A = screened_A(theta)
            return math.inf if A is None else float(np.max(np.abs(A)))

        def radius_of(theta: FloatArray) -> float:
            A = screened_A(theta)
            return math.inf if A is None else spectral_radius(A)

        amp_cap = options.amplification_cap
        with threadpool_limits(1):
            screening = screen_outputs(
                radius_of,
                lambda theta: feedback_measure(tracker.lin, xi_of(theta)) / fb_xi0,
                theta_start, basis, options.feedback_factor, options.screen_starts,
                options.screen_evaluations, options.screen_scale, options.seed, progress,
                None if amp_cap is None else amplification_of, amp_cap or math.inf,
            )  # fmt: skip
        theta0 = screening.theta
    sens0 = controller_sensitivity(tracker.lin, xi_of(theta0), maps)
    sens_cache = {theta0.tobytes(): sens0.derivatives}

    def sensitivities(theta: FloatArray) -> FloatArray:
        d = sens_cache.pop(theta.tobytes(), None)
        if d is None:
            d = controller_sensitivity(tracker.lin, xi_of(theta), maps).derivatives
        return _reduce(d, chart_yaw)

    p0 = evaluate(theta0)
    fb0 = fb_xi0
    limit = options.feedback_factor * fb0
    dA0 = np.tensordot(basis.T, _reduce(sens0.derivatives, chart_yaw), axes=1)
    rank = sensitivity_basis(dA0).shape[1] if basis.shape[1] else 0
    scale = max(1.0, float(np.linalg.norm(p0.A, 2)))
    size = float(np.max(np.abs(dA0))) if dA0.size else 0.0
    if p0.radius > options.target_radius and size <= SENSITIVITY_RTOL * scale:
        raise BMIInfeasible(
            f"{model.name}: controller synthesis stopped at iteration 0: dA11/dxi vanishes "
            f"along all {basis.shape[1]} gauge-fixed directions (max |dA| = {size:.1e}): H "
            f"cannot change A11 (rho = {p0.radius:.6g}; with {model.n_q - model.n_u} "
            "unactuated coordinate(s) every change of H recombines the same outputs)"
        )

    def jacobian(theta: FloatArray) -> FloatArray:
        return evaluate(theta).A

    def accept(theta: FloatArray, A_true: FloatArray) -> tuple[bool, str]:
        fb = evaluate(theta).feedback
        assert fb is not None
        if fb > limit:
            return False, f"feedback {fb / fb0:.3g}x > {options.feedback_factor:g}x"
        cap_A = options.amplification_cap
        if cap_A is not None and float(np.max(np.abs(A_true))) > cap_A:
            return False, f"max |A11| {float(np.max(np.abs(A_true))):.4g} > {cap_A:g}"
        why = refine(theta)
        return not why, why

    def constraint(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        return feedback_constraint(tracker.lin, xi_of(theta), maps, limit)

    trials: list[FloatArray] = []

    def on_step(rec: IterationRecord) -> None:
        tracker.record(rec, trials[-1] if trials else theta0, fb0)

    def jacobian_logged(theta: FloatArray) -> FloatArray:
        trials.append(theta.copy())
        return jacobian(theta)

    try:
        with threadpool_limits(1):
            result = iterate(
                theta0, jacobian_logged, sensitivities, options.target_radius,
                options.max_iterations, trust_radius=options.trust_radius,
                min_trust_radius=options.min_trust_radius, weight=options.weight,
                mode=options.mode, basis=basis, linear_constraint=constraint, accept=accept,
                progress=on_step, rounds=options.rounds, solver_options=DESIGN_SOLVER_OPTIONS,
            )  # fmt: skip
    except BMIInfeasible as exc:
        raise _infeasible(model, kind, tracker, exc) from None
    seconds = {"synthesis": time.perf_counter() - start}
    final = evaluate(result.theta)
    t0 = time.perf_counter()
    certificate = _certificate(final.A, list(result.approximations), result.W)
    seconds["certificate"] = time.perf_counter() - t0
    xi_final = xi_of(result.theta)
    notes: dict[str, Any] = {
        "gauge_rank_all_directions": int(
            sensitivity_basis(_reduce(sens0.derivatives, chart_yaw)).shape[1]
        ),
        "feedback_cap_factor": options.feedback_factor,
        "feedback_reference": "xi0 (H = B^T)",
        "spectral_radius_xi0": xi0_radius,
        "spectral_radius_bmi_start": p0.radius,
        "amplification_cap": options.amplification_cap,
        "amplification_xi0": float(np.max(np.abs(A_xi0))),
        "amplification_final": float(np.max(np.abs(final.A))),
        "outputs": [list(pair) for pair in options.outputs],
        "spectral_radius_start": spectral_radius(
            _reduce(tracker.lin.state_jacobian(xi_start).A11, chart_yaw)
        ),
    }
    if screening is not None:
        notes["screening"] = {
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
    if chart_yaw is not None:
        from synth.analysis.structure import yaw_column_error

        A11 = tracker.lin.state_jacobian(xi_final).A11
        notes["yaw_coordinate"] = options.yaw_coordinate
        notes["yaw_column_error"] = yaw_column_error(A11, chart_yaw)
        notes["spectral_radius_full_state"] = spectral_radius(A11)
    return SynthesisResult(
        kind="controller",
        model=model.name,
        model_hash=model.meta["hash"],
        orbit_hash=orbit_hash(orbit),
        modulo_yaw=options.modulo_yaw,
        measurement=None,
        parameters={"xi": {d: v.tolist() for d, v in xi_final.items()}},
        initial_parameters={"xi": {d: v.tolist() for d, v in xi_of(theta0).items()}},
        parameter_count=int(theta0.size),
        effective_parameters=int(basis.shape[1]),
        sensitivity_rank=int(rank),
        gauge="Delta H H^T = 0 (orthogonal to the gauge orbit H -> T H at the start)"
        + (", yaw column of H held at zero" if yaw is not None else ""),
        target_radius=options.target_radius,
        spectral_radius_initial=xi0_radius,
        spectral_radius_final=final.radius,
        spectral_radius_reference=float("nan"),
        eigenvalues_initial=eigenvalue_pairs(p0.eigenvalues),
        eigenvalues_final=eigenvalue_pairs(final.eigenvalues),
        converged=result.converged,
        reason=result.reason,
        iterations=tuple(tracker.records),
        feedback_initial=fb0,
        feedback_final=final.feedback,
        feedback_limit=limit,
        certificate=certificate,
        reprepares=tracker.reprepares,
        seconds=seconds,
        notes=notes,
    )


# ---------------------------------------------------------------- observer
def seed_observer_gains(
    model: Any,
    measurement: MeasurementModel,
    q: FloatArray,
    bandwidth: float,
    maps: Mapping[str, FloatArray],
) -> ObserverGains:
    """High-gain seed ``L0 = [2 w C+; w^2 C+]``, ``eps = 1``, mirrored by ``maps``.

    As :func:`synth.control.observer.high_gain_observer`, with the pseudo-inverse also
    when the measurements leave the yaw unobservable (no yaw angles): the yaw error is
    then not corrected, and its eigenvalue 1 is what "modulo yaw" removes.
    """
    C = measurement.jacobian(model, q)
    Cp = np.linalg.pinv(C)
    L0 = np.vstack([2.0 * bandwidth * Cp, bandwidth**2 * Cp])
    eta = np.concatenate([L0.ravel(order="F"), [1.0]])
    return observer_gains(eta, maps, model.n_x, measurement.size)


def estimation_error_test(
    model: Any,
    observer: Observer,
    domain: str,
    x0: FloatArray,
    velocity_error: float = VELOCITY_ERROR,
    reduction: float = OBSERVER_REDUCTION,
    samples: int = 200,
) -> dict[str, Any]:
    """Start the observer with ``velocity_error`` in every velocity estimate; one step.

    ``x_hat(0) = (q0, (1 - velocity_error) dq0)``. The estimation error
    ``max |x - x_hat|`` is sampled over the first step. The test passes when the error
    just before the impact is below ``reduction`` times its initial value.

    Returns:
        ``{"passed", "initial_error", "final_error", "reduction", "peak_ratio",
        "failure"}`` (plain values; ``failure`` names a simulation error, else ``""``).
    """
    from synth.sim.hybrid import simulate

    n, n_q = model.n_x, model.n_q
    x0 = np.asarray(x0, dtype=float)
    x_hat0 = x0.copy()
    x_hat0[n_q:] *= 1.0 - velocity_error
    e0 = float(np.max(np.abs(x0 - x_hat0)))
    out: dict[str, Any] = {
        "velocity_error": velocity_error,
        "required_reduction": reduction,
        "initial_error": e0,
        "failure": "",
    }
    try:
        sim = simulate(model, observer, domain, np.concatenate([x0, x_hat0]), steps=1)
    except HybridSimulationError as exc:
        out.update(passed=False, final_error=float("nan"), reduction=float("nan"))
        out.update(peak_ratio=float("nan"), failure=" ".join(str(exc).split()))
        return out
    rec = sim.steps[0]
    ts = np.linspace(rec.t_start, rec.t_impact, samples)
    errors = np.array([float(np.max(np.abs(xa[:n] - xa[n:]))) for xa in rec.trajectory(ts).T])
    final = errors[-1]
    out.update(
        passed=bool(final <= reduction * e0),
        final_error=float(final),
        reduction=float(final / e0),
        peak_ratio=float(np.max(errors) / e0),
        step_time=float(rec.duration),
    )
    return out


def synthesize_observer(
    lin: OrbitLinearization,
    orbit: Any,
    options: ObserverOptions = ObserverOptions(),
    progress: Progress | None = None,
    gains0: ObserverGains | None = None,
) -> SynthesisResult:
    """Iterative BMI synthesis of ``eta`` for ``rho(A22) <= target`` (module docstring).

    Args:
        lin: The orbit's linearization, prepared with ``options.measurement(model)``.
        orbit: The ``ClosedLoopOrbit`` (nonlinear test, hashes).
        options: :class:`ObserverOptions`.
        progress: Called with one line per iteration.
        gains0: Seed gains (default :func:`seed_observer_gains` at ``options.bandwidth``).

    Raises:
        BMIInfeasible: A BMI step is infeasible (one line naming the iteration and why).
        SynthesisError: No measurement model in ``lin``, or a failed numpy check.
    """
    start = time.perf_counter()
    model = lin.model
    kind = "observer"
    measurement = lin.measurement
    if measurement is None:
        raise SynthesisError(f"{model.name}: the linearization has no measurement model")
    n, zeta = model.n_x, measurement.size
    maps = observer_parameter_maps(model, measurement, lin.domains[0])
    if gains0 is None:
        gains0 = seed_observer_gains(
            model, measurement, lin.x0[: model.n_q], options.bandwidth, maps
        )
    yaw = None if options.yaw_measurements else _yaw_index(model, options.yaw_coordinate)
    eta0 = observer_sensitivity(lin, gains0, maps).parameters
    L0 = gains0.L0[lin.domains[0]]
    rows = np.max(np.abs(L0), axis=1)
    rows = np.where(rows > 0.0, rows, 1.0)
    S = np.concatenate([np.tile(rows, zeta), [1.0]])  # vec L0 is column-major: row = k % n
    p = eta0.size
    basis = np.eye(p)[:, :-1]  # eps fixed: the gauge of L = L0 / eps
    tracker = _Tracker(lin, kind, progress)

    def gains_of(phi: FloatArray) -> ObserverGains:
        return observer_gains(eta0 + S * phi, maps, n, zeta)

    def evaluate(phi: FloatArray) -> _Point:
        key = phi.tobytes()
        if key not in tracker.points:
            jac = tracker.lin.error_jacobian(gains_of(phi), estimate_error=True)
            A = _reduce(jac.A22, yaw)
            tracker.points[key] = _Point(
                A, spectral_radius(A), eigenvalues(A), jac.error_estimate, None
            )
        return tracker.points[key]

    def accept(phi: FloatArray, _A: FloatArray) -> tuple[bool, str]:
        why = tracker.refine(phi, options.tol, evaluate, tracker.lin.controller, gains_of(phi))
        return not why, why

    def sensitivities(phi: FloatArray) -> FloatArray:
        d = observer_sensitivity(tracker.lin, gains_of(phi), maps).derivatives
        return _reduce(S[:, None, None] * d, yaw)

    trials: list[FloatArray] = []

    def jacobian(phi: FloatArray) -> FloatArray:
        trials.append(phi.copy())
        return evaluate(phi).A

    def on_step(rec: IterationRecord) -> None:
        tracker.record(rec, trials[-1], None)

    phi = np.zeros(p)
    p0 = evaluate(phi)
    dA0 = sensitivities(phi)
    rank = sensitivity_basis(np.tensordot(basis.T, dA0, axes=1)).shape[1]
    target = options.target()
    r = options.trust_radius
    approximations: list[FloatArray] = []
    W = None
    checks: list[dict[str, Any]] = []
    reason = ""
    converged = False
    nonlinear_seconds = 0.0
    while True:
        budget = options.max_iterations - tracker.iteration
        if budget <= 0:
            reason = reason or f"iteration budget {options.max_iterations} spent"
            break
        tracker.offset = tracker.iteration
        try:
            with threadpool_limits(1):
                result: IterationResult = iterate(
                    phi, jacobian, sensitivities, target, budget, trust_radius=r,
                    min_trust_radius=options.min_trust_radius, weight=options.weight,
                    mode=options.mode, basis=basis, accept=accept, progress=on_step,
                    rounds=options.rounds,
                    solver_options=DESIGN_SOLVER_OPTIONS,
                )  # fmt: skip
        except BMIInfeasible as exc:
            raise _infeasible(model, kind, tracker, exc) from None
        phi = result.theta
        approximations += list(result.approximations)
        W = result.W if result.W is not None else W
        if result.history:
            r = result.history[-1].trust_radius
        reason = result.reason
        converged = result.converged
        if not result.converged or not options.nonlinear_check:
            break
        t0 = time.perf_counter()
        observer = Observer(orbit.controller, measurement, gains_of(phi))
        check = estimation_error_test(model, observer, lin.domains[0], lin.x0)
        nonlinear_seconds += time.perf_counter() - t0
        check["linear_target"] = target
        check["spectral_radius"] = evaluate(phi).radius
        check["iteration"] = tracker.iteration
        checks.append(check)
        if progress is not None:
            verdict = "passed" if check["passed"] else "failed"
            progress(
                f"observer nonlinear test at rho {check['spectral_radius']:.3g}: error "
                f"{check['initial_error']:.3g} -> {check['final_error']:.3g} in the first "
                f"step (peak {check['peak_ratio']:.3g}x) {verdict}"
                + (f" ({check['failure']})" if check["failure"] else "")
            )
        if check["passed"]:
            break
        target *= options.continuation_factor
        reason = f"nonlinear test failed at rho {check['spectral_radius']:.3g}; continuing"
    seconds = {"synthesis": time.perf_counter() - start - nonlinear_seconds}
    seconds["nonlinear"] = nonlinear_seconds
    final = evaluate(phi)
    t0 = time.perf_counter()
    certificate = _certificate(final.A, approximations, W)
    seconds["certificate"] = time.perf_counter() - t0
    gains_final = gains_of(phi)
    nonlinear = checks[-1] if checks else None
    if nonlinear is not None:
        nonlinear = {**nonlinear, "attempts": len(checks)}
    return SynthesisResult(
        kind="observer",
        model=model.name,
        model_hash=model.meta["hash"],
        orbit_hash=orbit_hash(orbit),
        modulo_yaw=yaw is not None,
        measurement={
            "bodies": list(measurement.bodies),
            "components": list(measurement.components),
        },
        parameters=_gains_record(gains_final),
        initial_parameters=_gains_record(gains0),
        parameter_count=int(p),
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
        certificate=certificate,
        nonlinear=nonlinear,
        reprepares=tracker.reprepares,
        seconds=seconds,
        notes={
            "nonlinear_attempts": checks,
            "final_linear_target": target,
            "yaw_coordinate": options.yaw_coordinate,
        },
    )


def _gains_record(gains: ObserverGains) -> dict[str, Any]:
    return {
        "L0": {d: np.asarray(v).tolist() for d, v in gains.L0.items()},
        "eps": {d: float(v) for d, v in gains.eps.items()},
    }


# ---------------------------------------------------------------- checks
def reference_radius(
    result: SynthesisResult, orbit: Any, lin: OrbitLinearization, controller: Any = None
) -> float:
    """The final spectral radius of ``result`` by the CVODES reference route.

    Controller: :func:`synth.analysis.reference.state_feedback_jacobian` with the designed
    xi; observer: :func:`~synth.analysis.reference.output_feedback_jacobian`'s A22 with the
    designed gains. Reduced modulo yaw as the synthesis was.
    """
    from synth.analysis.reference import output_feedback_jacobian, state_feedback_jacobian
    from synth.synthesis.results import controller_from_result, observer_from_result

    model = lin.model
    if result.kind == "controller":
        ctl = controller_from_result(result, orbit)
        jac = state_feedback_jacobian(model, ctl, orbit.domain, orbit.x0, step_times=lin.step_times)
        A = jac.A11
        if result.modulo_yaw:
            yaw = _yaw_index(model, result.notes["yaw_coordinate"])
            dep = jac.section.dependent
            A = _reduce(A, yaw if yaw < dep else yaw - 1)
    else:
        obs = observer_from_result(result, orbit, controller)
        A = output_feedback_jacobian(
            model, obs, orbit.domain, orbit.x0, step_times=lin.step_times
        ).A22
        if result.modulo_yaw:
            A = _reduce(A, _yaw_index(model, result.notes["yaw_coordinate"]))
    return spectral_radius(A)


def stride_contraction(
    model: Any,
    controller: Any,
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
        ``{"deviations", "ratios", "strides_completed", "failure"}``.
    """
    from synth.cycle import Section, domain_cycle
    from synth.sim.hybrid import simulate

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
    d = domain
    for _ in range(strides):
        try:
            sim = simulate(model, controller, d, x, steps=steps)
        except HybridSimulationError as exc:
            failure = " ".join(str(exc).split())
            break
        x, d = sim.x, sim.domain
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


# ---------------------------------------------------------------- both
def _relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def design(
    model: Any,
    orbit: Any,
    controller_options: ControllerOptions | None = ControllerOptions(),
    observer_options: ObserverOptions | None = ObserverOptions(),
    progress: Progress | None = None,
    reference: bool = True,
) -> tuple[DesignResult, dict[str, float]]:
    """Both syntheses on ``orbit`` (either may be skipped with ``None``).

    One linearization is prepared (with the observer's measurements and seed), shared by
    both syntheses. The final spectral radii are re-verified by the CVODES route when
    ``reference`` (a mismatch beyond ``REFERENCE_RTOL`` is recorded in the result's
    notes as ``reference_agrees = False``).

    Returns:
        ``(result, seconds)`` with ``seconds["prepare"]`` the preparation time.
    """
    domain = orbit.domain
    step_times = orbit.step_times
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
    lin = prepare_design(
        model, orbit.controller, domain, orbit.x0, step_times, measurement, gains0, tol
    )
    seconds = {"prepare": time.perf_counter() - t0}
    ctl = obs = None
    if controller_options is not None:
        ctl = synthesize_controller(lin, orbit, controller_options, progress)
    if observer_options is not None:
        obs = synthesize_observer(lin, orbit, observer_options, progress, gains0)
    if reference:
        checked: list[SynthesisResult | None] = []
        for res in (ctl, obs):
            if res is None:
                checked.append(None)
                continue
            t1 = time.perf_counter()
            ref = reference_radius(res, orbit, lin)
            res.seconds["reference"] = time.perf_counter() - t1
            rel = _relative(res.spectral_radius_final, ref)
            notes = {**res.notes, "reference_relative_difference": rel}
            notes["reference_agrees"] = rel <= REFERENCE_RTOL
            checked.append(replace(res, spectral_radius_reference=ref, notes=notes))
        ctl, obs = checked
    opts = {
        "controller": None if controller_options is None else asdict(controller_options),
        "observer": None if observer_options is None else asdict(observer_options),
    }
    return DesignResult(ctl, obs, opts), seconds
