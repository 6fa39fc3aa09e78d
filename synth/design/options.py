"""Options and constants of the robot design (:mod:`synth.design`).

:class:`ControllerOptions` and :class:`ObserverOptions` are the settings of
:func:`~synth.design.controller.synthesize_controller` and
:func:`~synth.design.observer.synthesize_observer` (read from TOML by
:mod:`synth.design.settings`); the constants below are their defaults and the
tolerances every part of the design shares, each with the reason for its value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, get_args

from modelgen.runtime import GeneratedModel
from synth.control.observer import EULER_COMPONENTS, IMU_BODIES, MeasurementModel
from synth.errors import InvalidInput
from synth.synthesis.settings import DEFAULT_SOLVER_OPTIONS, KAPPA

__all__ = [
    "ControllerMethod",
    "ObserverMethod",
    "CONTROLLER_METHODS",
    "OBSERVER_METHODS",
    "CONTROLLER_TARGET",
    "OBSERVER_TARGET",
    "OBSERVER_TARGET_NO_YAW",
    "MODULO_YAW_SETS",
    "FEEDBACK_GAIN_FACTOR",
    "FEEDBACK_ROWS",
    "FEEDBACK_LINEAR_MARGIN",
    "SEED_BANDWIDTH",
    "OBSERVER_REDUCTION",
    "OBSERVER_START_TOL",
    "OBSERVER_TEST_STEPS",
    "OBSERVER_STRUCTURES",
    "CONTINUATION_FACTOR",
    "DESIGN_COLLOCATION_TOL",
    "DESIGN_SOLVER_OPTIONS",
    "OBSERVER_KAPPA",
    "REFERENCE_RTOL",
    "ControllerOptions",
    "ObserverOptions",
    "EventOptions",
    "EVENT_BETA_MAX",
    "EVENT_RATE_MARGIN",
]

#: The controller syntheses: the joint BMI steps, BFGS on the trace-certified rate, BFGS
#: on the true rho with the transient bounded, or BFGS on the true rho (the baseline).
ControllerMethod = Literal["bmi", "trace", "bounded", "bfgs"]
CONTROLLER_METHODS: tuple[ControllerMethod, ...] = get_args(ControllerMethod)
#: The observer syntheses: the joint BMI steps, or BFGS on the trace-certified rate.
ObserverMethod = Literal["bmi", "trace"]
OBSERVER_METHODS: tuple[ObserverMethod, ...] = get_args(ObserverMethod)
#: Target of the controller's stride spectral radius rho(A11), full-state and modulo yaw
#: (the paper's one-step 0.7621 is 0.581 per stride).
CONTROLLER_TARGET = 0.6
#: Targets of the observer's rho(A22): with 15 IMU angles; without the yaw angles (A22
#: reduced modulo yaw).
OBSERVER_TARGET = 1e-5
OBSERVER_TARGET_NO_YAW = 1e-3
#: The measurement sets of the observers designed without the IMU yaw angles (the yaw
#: unobservable, the BMI on A22 without its yaw row and column, Remark 9), by name: each
#: IMU body's roll and pitch (the paper's set without yaw), and the same plus each body's
#: gyro rate about the world vertical (real IMUs have it; it does not depend on the yaw
#: position, so Prop. 1 holds). The value is :attr:`ObserverOptions.yaw_rate`.
MODULO_YAW_SETS = {"no_yaw": False, "no_yaw_gyro": True}
#: The largest ``||du/dx||_2`` over the orbit may grow to this multiple of its initial
#: value. A descent on rho alone drives the decoupling matrix towards singular, where the
#: feedback grows without bound and the first-order model of a step no longer holds;
#: three times the feedback of xi_0 (the paper's 20 ms settling) stays physical.
FEEDBACK_GAIN_FACTOR = 3.0
#: Stage gains entering the linearized feedback constraint (the largest ones). A fixed
#: count keeps one cached DPP problem; the accept check guards all the other stages.
FEEDBACK_ROWS = 16
#: The linearized constraint aims this fraction below the cap, so that the linearization
#: error of ``sigma_max`` seldom pushes a trial over it.
FEEDBACK_LINEAR_MARGIN = 0.02
#: Bandwidth (rad/s) of the high-gain seed observer the synthesis starts from; on
#: biped3d's orbit with the 15 IMU angles this seed is unstable (``rho(A22) > 1``), and
#: the synthesis, not the seed's bandwidth, makes the observer converge.
SEED_BANDWIDTH = 10.0
#: The nonlinear observer test (:func:`~synth.design.observer.estimation_error_test`),
#: from the paper's 90 % velocity-estimate error in both directions (0.1x and 1.9x),
#: judges what matters physically: the robot walks ``OBSERVER_TEST_STEPS`` steps
#: (friction cone enforced) and the estimate has converged by the end of step 5 (paper
#: fig. 5), its error at most ``OBSERVER_REDUCTION`` of its start. A millionth of a
#: 90 % velocity error is far below any IMU's resolution. How the error moves inside
#: the first steps (a high-gain observer peaks) is reported, not judged: if it carries
#: the robot off the gait the walk falls.
OBSERVER_REDUCTION = 1e-6
OBSERVER_TEST_STEPS = 100
#: Bracket width (fraction of the true velocity) at which the bisection for the largest
#: velocity-estimate error an observer passes stops
#: (:func:`~synth.design.observer.largest_passing_start`): from 90 %, 1 % after the first
#: test and 7 halvings (0.9 / 2^7 = 0.007).
OBSERVER_START_TOL = 0.01
#: The observer gains the synthesis moves: ``"channels"``, the per-channel high-gain
#: family ``L0 = [C+ diag(a); C+ diag(b)]`` (2 zeta parameters,
#: :func:`~synth.control.observer.high_gain_directions`), or ``"full"``, every entry of
#: ``L0`` (the paper's eta). Both reach a small linear rate from the seed, but a small
#: ``rho(A22)`` bounds only the linearized error: the full ``L0`` gets there with gains
#: whose nonlinear estimation error, from the paper's 90 % velocity error, can grow over
#: the first step, while the channel family keeps each measured channel's correction
#: its own (:func:`~synth.design.observer.estimation_error_test` decides).
OBSERVER_STRUCTURES = ("channels", "full")
#: A failed nonlinear test continues the synthesis towards a target this much lower.
CONTINUATION_FACTOR = 0.1
#: Collocation tolerance of the design's linearization: the error it leaves in ``A``
#: (against CVODES, ``bench/poincare.py``) stays far below the ``REFERENCE_RTOL``
#: agreement the reference check asks of the final spectral radius, on a coarser mesh
#: than a tighter tolerance needs.
DESIGN_COLLOCATION_TOL = 1e-8
#: Clarabel options of the design's BMI steps: the engine's with tighter tolerances. The
#: engine rechecks the trust region ``||Delta||^2 <= r^2`` to 1e-6 relative; with the
#: trust region active, gaps of 1e-9 keep the solutions within that recheck.
DESIGN_SOLVER_OPTIONS: Mapping[str, Any] = {
    **DEFAULT_SOLVER_OPTIONS,
    **{key: 1e-9 for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas")},
}
#: Transient cap of the observer's certificates: a high-gain observer peaks (its error
#: grows before it decays, Khalil), so its ``W`` needs a wider range than the
#: controller's ``KAPPA``; ``sqrt(1e6)`` = 1000x growth of the estimation error at most.
OBSERVER_KAPPA = 1e6
#: Largest extrapolation of an accepted BMI step along its direction
#: (:func:`~synth.synthesis.iteration.iterate`): six doublings. Far from a solution the
#: true map often keeps improving well beyond the trust region, and each doubling costs
#: one true Jacobian, not a bisection of SDPs.
MAX_STEP_SCALE = 64.0
#: The final spectral radius must agree with the CVODES reference route to this
#: (relative): the collocation error bound (DESIGN_COLLOCATION_TOL) times the
#: eigenvalue condition of well-separated eigenvalues, with margin.
REFERENCE_RTOL = 1e-6


@dataclass(frozen=True)
class ControllerOptions:
    """Options of :func:`~synth.design.controller.synthesize_controller`.

    Attributes:
        target_radius: Stop when the certified rate of the true A11 (reduced modulo yaw),
            a bound on its rho, is below this.
        max_iterations: BMI steps, accepted or rejected.
        trust_radius: Initial trust radius in xi (dimensionless entries of H).
        min_trust_radius: Stop when the trust radius falls below this.
        feedback_factor: Cap on the feedback measure relative to its initial value.
        modulo_yaw: Remark 9: H's yaw column held at zero, BMI on A11 without yaw.
        yaw_coordinate: Name of the yaw coordinate of the model.
        kappa: Transient cap of every certificate, ``I <= W <= kappa I``: an accepted
            design has ``||A11^k||_2 <= sqrt(kappa) rate^k``; the bounded method holds
            ``max_k ||A11^k||_2 <= sqrt(kappa)``.
        method: ``"bmi"`` (the joint BMI steps), ``"trace"`` (BFGS on the trace-certified
            rate ``gamma_kappa``, :mod:`synth.synthesis.trace`: the same transient bound
            ``sqrt(kappa)``), ``"bounded"`` (BFGS on the true rho with
            ``max_k ||A11^k||_2 <= sqrt(kappa)`` as an exact penalty,
            :func:`~synth.synthesis.nonsmooth.bounded_radius_gradient`) or ``"bfgs"``
            (the nonsmooth baseline: BFGS on the true rho, no transient bound).
        bfgs_evaluations: True-Jacobian evaluations of the two BFGS methods.
        tol: Collocation tolerance the true Jacobian must keep.
        outputs: The starting output matrix: ``H = B^T`` (xi0, the actuated joints)
            with the rows of these joints of the first domain replaced by these
            coordinates, e.g. ``(("qRHS", "qx"), ("qRHF", "qy"))`` (the stance hip holds
            torso pitch and roll); mirrored into the other domain. Empty: the
            linearization's controller.
        screen_starts: Derivative-free local searches
            (:func:`~synth.design.controller.screen_outputs`) before the BMI, from the
            start and from seeded perturbations of it; 0: none.
        screen_evaluations: True-Jacobian evaluations per screening search.
        screen_scale: Standard deviation of the perturbations (entries of H).
        seed: Seed of the perturbations.
        amplification_cap: Screening only: largest entry of ``A11`` its end points may
            have (``None``: no cap). The screening minimises rho, which bounds the decay,
            not the transient: a screened xi may have a small rho and large entries of
            ``A11``, whose transient carries a walk off the orbit from small offsets. The
            BMI bounds the transient by ``kappa`` instead.
        max_step_scale: Largest extrapolation of an accepted BMI step along its
            direction (1: the plain trust-region step).
        settling_time: Output dynamics of the designed controller, the 2 % settling
            time (s) of ``y'' + k1 y' + k0 y = 0``; ``None`` keeps the orbit's gains (the
            paper's 20 ms). The BMI runs at these gains and the design stores them.
    """

    target_radius: float = CONTROLLER_TARGET
    max_iterations: int = 80
    trust_radius: float = 0.5
    min_trust_radius: float = 1e-6
    feedback_factor: float = FEEDBACK_GAIN_FACTOR
    modulo_yaw: bool = False
    yaw_coordinate: str = "qz"
    kappa: float = KAPPA
    method: ControllerMethod = "bmi"
    bfgs_evaluations: int = 200
    tol: float = DESIGN_COLLOCATION_TOL
    outputs: tuple[tuple[str, str], ...] = ()
    screen_starts: int = 0
    screen_evaluations: int = 1000
    screen_scale: float = 1.0
    seed: int = 0
    amplification_cap: float | None = None
    max_step_scale: float = MAX_STEP_SCALE
    settling_time: float | None = None

    def __post_init__(self) -> None:
        if self.method not in CONTROLLER_METHODS:
            raise InvalidInput(
                f"controller method must be one of {', '.join(CONTROLLER_METHODS)}, "
                f"got {self.method!r}"
            )
        if self.settling_time is not None and not (
            math.isfinite(self.settling_time) and self.settling_time > 0
        ):
            raise InvalidInput(
                f"controller settling_time must be a finite number > 0 s, got "
                f"{self.settling_time!r}"
            )
        if not (math.isfinite(self.kappa) and self.kappa >= 1):
            # I <= W <= kappa I needs kappa >= 1; the bounded method's cap is sqrt(kappa)
            raise InvalidInput(f"controller kappa must be a finite number >= 1, got {self.kappa!r}")


@dataclass(frozen=True)
class ObserverOptions:
    """Options of :func:`~synth.design.observer.synthesize_observer`.

    Attributes:
        target_radius: Linear target; default ``OBSERVER_TARGET`` with yaw measurements,
            ``OBSERVER_TARGET_NO_YAW`` without (then on A22 without yaw).
        yaw_measurements: Measure the yaw of every IMU body (the paper's set); without,
            the yaw is unobservable and the design is modulo yaw (Remark 9).
        yaw_rate: Every IMU body also reports its gyro's rate about the world vertical
            (``"yaw_rate"``); with ``yaw_measurements`` false: no yaw angles plus gyro z.
        bodies: The IMU bodies (default ``IMU_BODIES``, else every body of the model).
        components: The angles each body reports (default yaw, roll and pitch, or roll
            and pitch without yaw measurements; e.g. ``("pitch",)`` for a planar model);
            ``yaw_rate`` adds ``"yaw_rate"``.
        bandwidth: Bandwidth of the seed, rad/s.
        max_iterations: BMI steps in all (continuations included).
        trust_radius: Initial trust radius in the scaled coordinates ``phi``.
        min_trust_radius: Stop when the trust radius falls below this.
        kappa: Transient cap of every certificate, ``I <= W <= kappa I``.
        nonlinear_check: Run :func:`~synth.design.observer.estimation_error_test` and
            continue until it passes.
        continuation_factor: Target reduction per continuation.
        yaw_coordinate: Name of the yaw coordinate.
        tol: Collocation tolerance the true Jacobian must keep.
        max_step_scale: Largest extrapolation of an accepted BMI step along its
            direction (1: the plain trust-region step).
        method: ``"bmi"`` (the joint BMI steps) or ``"trace"`` (BFGS on the
            trace-certified rate ``gamma_kappa`` of A22, :mod:`synth.synthesis.trace`).
        bfgs_evaluations: True-Jacobian evaluations of the trace method in all
            (continuations included).
        structure: The gains moved, one of ``OBSERVER_STRUCTURES``.
    """

    target_radius: float | None = None
    yaw_measurements: bool = True
    yaw_rate: bool = False
    bodies: tuple[str, ...] | None = None
    components: tuple[str, ...] | None = None
    bandwidth: float = SEED_BANDWIDTH
    max_iterations: int = 19
    trust_radius: float = 1.0
    min_trust_radius: float = 1e-6
    kappa: float = OBSERVER_KAPPA
    nonlinear_check: bool = True
    continuation_factor: float = CONTINUATION_FACTOR
    yaw_coordinate: str = "qz"
    tol: float = DESIGN_COLLOCATION_TOL
    max_step_scale: float = MAX_STEP_SCALE
    method: ObserverMethod = "bmi"
    bfgs_evaluations: int = 1500
    structure: str = "channels"

    def __post_init__(self) -> None:
        if self.method not in OBSERVER_METHODS:
            raise InvalidInput(
                f"observer method must be one of {', '.join(OBSERVER_METHODS)}, got {self.method!r}"
            )
        if self.structure not in OBSERVER_STRUCTURES:
            raise InvalidInput(
                f"observer structure must be one of {', '.join(OBSERVER_STRUCTURES)}, "
                f"got {self.structure!r}"
            )

    def target(self) -> float:
        """The linear target in effect."""
        if self.target_radius is not None:
            return self.target_radius
        return OBSERVER_TARGET if self.yaw_measurements else OBSERVER_TARGET_NO_YAW

    def measurement(self, model: GeneratedModel) -> MeasurementModel:
        """The measurement: (yaw,) roll, pitch (and yaw rate) of the IMU bodies."""
        bodies = self.bodies
        if bodies is None:
            bodies = IMU_BODIES if set(IMU_BODIES) <= set(model.bodies) else tuple(model.bodies)
        components = self.components
        if components is None:
            components = EULER_COMPONENTS if self.yaw_measurements else ("roll", "pitch")
        if self.yaw_rate and "yaw_rate" not in components:
            components = (*components, "yaw_rate")
        return MeasurementModel(tuple(bodies), tuple(components))


#: Bound on every correction of the stride-level layer, rad: the end configuration of a
#: step moves by at most this much per actuated joint. A tighter bound gives up the
#: largest pushes (the update is too weak to catch them); a looser one lets one update
#: overshoot into a fall.
EVENT_BETA_MAX = 0.05
#: The layer's rate per step: the least certified one at ``kappa`` times this. At the
#: least rate the certificate's transient constant sits at its cap; a few per cent
#: slower lets it fall (a deadbeat update is the fastest and the most fragile).
EVENT_RATE_MARGIN = 1.05


@dataclass(frozen=True)
class EventOptions:
    """Options of :func:`~synth.design.event.design_event_layer` (the stride-level layer).

    Attributes:
        joints: The corrected joints (coordinate names); ``None``: the actuated joints.
        shapes: Shape terms ``(a, c)`` of ``((1 + s)/2)^a ((1 - s)/2)^c`` (``a >= 2``:
            zero value and slope at the step's start); default the end-moving cubic.
        rate: Rate per step to certify; ``None``: the least certified one at ``kappa``
            times ``rate_margin``.
        rate_margin: See ``rate`` (``>= 1``).
        rate_atol: Bisection tolerance of the least rate.
        kappa: Cap of ``I <= W_d <= kappa I``; the certificate bounds the transient by
            ``sqrt(kappa)``.
        beta_max: Bound on every ``|beta_i|``, rad.
        modulo_yaw: Leave the heading alone (stability modulo yaw); default full state.
        region: Design the largest certified region on which ``|beta_i| <= beta_max``
            and scale ``beta`` into it (:mod:`synth.design.event`); ``False``: the least
            cond W and the peak bound only.
    """

    joints: tuple[str, ...] | None = None
    shapes: tuple[tuple[int, int], ...] = ((3, 0),)
    rate: float | None = None
    rate_margin: float = EVENT_RATE_MARGIN
    rate_atol: float = 1e-3
    kappa: float = KAPPA
    beta_max: float = EVENT_BETA_MAX
    modulo_yaw: bool = False
    region: bool = True

    def __post_init__(self) -> None:
        if self.rate is not None and not (0.0 < self.rate <= 1.0):
            raise InvalidInput(f"event rate must be in (0, 1] per step, got {self.rate!r}")
        if not (math.isfinite(self.rate_margin) and self.rate_margin >= 1.0):
            raise InvalidInput(f"event rate_margin must be a number >= 1, got {self.rate_margin!r}")
        if not (0.0 < self.rate_atol < 1.0):
            raise InvalidInput(f"event rate_atol must be in (0, 1), got {self.rate_atol!r}")
        if not (math.isfinite(self.kappa) and self.kappa >= 1.0):
            raise InvalidInput(f"event kappa must be a finite number >= 1, got {self.kappa!r}")
        if not (math.isfinite(self.beta_max) and self.beta_max > 0.0):
            raise InvalidInput(f"event beta_max must be a number > 0 rad, got {self.beta_max!r}")
