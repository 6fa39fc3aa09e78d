r"""The walk engine of the sec. 6 experiments: long observer-in-the-loop walks, metrics.

:func:`walk` runs the augmented closed loop (plant ``x`` driven by Gamma(x_hat),
estimate ``x_hat`` reset at impacts; :class:`~synth.control.observer.Observer`) from the
start of the orbit's first domain, step by step
(:func:`~synth.sim.hybrid.simulate_steps`), so that a walk that falls stops at the
failing step and reports it (:class:`Failure`: the step, the error class and its
one-line message) instead of raising; an optional :class:`Push` acts during one step.
The paper's experiments built on it (velocity error, push, yaw comparison) are
:mod:`synth.experiments.paper`.

Metrics, per step start ``k = 0..n`` (``k`` = impacts so far; ``k = 0`` the initial state):

* ``distance``: ``|x_k - x*_v|_2`` of the plant's post-impact state to the orbit's start
  state of that step's domain ``v`` (``x*`` of the first domain is ``orbit.x0``, the
  others follow from the stride mirror, ``x*_next = S^-1 x*``), over all of
  ``(q, dq)`` in rad and rad/s. *Modulo yaw*: without the yaw coordinate and its rate
  (the yaw-free phasing variable makes the heading a neutral direction: a perturbed walk
  settles on a new heading, not on the orbit's).
* ``estimation_error``: ``|x_k - x_hat_k|_2`` (rad, rad/s), full or modulo yaw likewise.
* ``yaw_estimation_error``: ``qz - qz_hat`` (rad) of the yaw coordinate (3D models).
* ``heading``: the torso yaw (rad) averaged over time over the last stride (one step of
  each domain of the cycle) ending at impact ``k``; ``nan`` before the first full stride.

The yaw coordinate is found numerically (:func:`yaw_coordinate`): the base coordinate
that turns every body about the world vertical. Units: s, m, rad, rad/s, N.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.compiled import compiled_functions
from synth.control.event import EventUpdate
from synth.control.feedback import require_model
from synth.control.observer import Observer
from synth.cycle import domain_cycle, stride_mirror
from synth.errors import HybridSimulationError, InvalidInput
from synth.gaits.orbit import ClosedLoopOrbit
from synth.persistence import finite_or_none
from synth.sim.disturbance import Disturbance, check_point
from synth.sim.hybrid import INTEGRATORS, simulate_steps
from synth.sim.records import StepRecord

__all__ = [
    "PAPER_FORCE",
    "PAPER_PUSH_STEP",
    "Failure",
    "Push",
    "WalkSettings",
    "WalkTrace",
    "WalkResult",
    "orbit_start_states",
    "walk",
    "yaw_coordinate",
]

Array = np.ndarray

#: The paper's push: 70 N on the centre of mass, world x (frontal plane), fig. 3.
PAPER_FORCE = (70.0, 0.0, 0.0)
#: The pushed step (1-based), fig. 3.
PAPER_PUSH_STEP = 5


@dataclass(frozen=True)
class WalkSettings:
    """Integration and recording settings of a walk.

    Attributes:
        rtol: DOP853 relative tolerance (walks of 100 steps; 1e-8 keeps a stride near
            0.3 s on biped3d with an observer).
        atol: DOP853 absolute tolerance (rad, rad/s).
        mu: Stance-foot friction coefficient checked by the simulator; ``None``: only
            the unilateral contact (normal force and impulse) is checked.
        sample_dt: Spacing (s) of the recorded trace (figures, heading, COM path).
        modulo_yaw: Report ``final_distance`` and ``final_estimation_error`` without the
            yaw coordinate and its rate (no effect on models without yaw).
        max_step_time: Longest allowed step (s) before ``GuardNotReached``.
        integrator: The simulator's route (:func:`synth.sim.hybrid.simulate`):
            ``"auto"`` (the compiled stepper), ``"compiled"`` or ``"scipy"`` (the
            reference, e.g. to time the walk itself on both, ``bench.simulate``).
    """

    rtol: float = 1e-8
    atol: float = 1e-8
    mu: float | None = None
    sample_dt: float = 0.004
    modulo_yaw: bool = True
    max_step_time: float = 2.0
    integrator: str = "auto"

    def __post_init__(self) -> None:
        for name in ("rtol", "atol", "sample_dt", "max_step_time"):
            if not getattr(self, name) > 0:
                raise InvalidInput(f"WalkSettings.{name} must be > 0, got {getattr(self, name)}")
        if self.integrator not in INTEGRATORS:
            routes = ", ".join(map(repr, INTEGRATORS))
            raise InvalidInput(
                f"WalkSettings.integrator must be one of {routes}, got {self.integrator!r}"
            )


@dataclass(frozen=True)
class Push:
    """A constant force during part of one step (fig. 3).

    The window is ``[t_k + onset T, t_k + (onset + duration) T)`` with ``t_k`` the actual
    start of step ``step`` and ``T`` the orbit's step time; it ends early if the step does.

    Attributes:
        force: ``(3,)`` world force, N.
        step: The pushed step, 1-based.
        onset: Start of the window after the step's start, fraction of ``T``.
        duration: Length of the window, fraction of ``T``.
        point: ``"com"`` or a point name of the model.
    """

    force: tuple[float, float, float] = PAPER_FORCE
    step: int = PAPER_PUSH_STEP
    onset: float = 0.4
    duration: float = 0.2
    point: str = "com"

    def __post_init__(self) -> None:
        if self.step < 1:
            raise InvalidInput(f"Push.step is 1-based, got {self.step}")
        if not (self.onset >= 0 and self.duration > 0):
            raise InvalidInput(f"Push window needs onset >= 0, duration > 0: {self}")

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON description."""
        return {
            "force": [float(f) for f in self.force],
            "step": self.step,
            "onset": self.onset,
            "duration": self.duration,
            "point": self.point,
        }


@dataclass(frozen=True)
class Failure:
    """How and where a walk fell.

    Attributes:
        step: The step (1-based) during which the simulator stopped.
        error: The error class, e.g. ``"ContactInfeasible"``.
        message: Its one-line message.
        t: Time of the failure, s.
        domain: Domain of the failing step.
        max_torque: Largest ``|u|`` (N m) of the feedback at the last state the simulator
            reached (``None`` if unknown): a finite escape of the feedback, e.g. a
            singular decoupling matrix, shows as an enormous torque with
            ``IntegrationFailed``.
        x: The plant's state at ``t`` ``(n_x,)``, if the simulator knew it (the
            animation's last frame; not in :meth:`to_json`).
    """

    step: int
    error: str
    message: str
    t: float
    domain: str
    max_torque: float | None = None
    x: Any = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """Plain-JSON description."""
        return {
            "step": self.step,
            "error": self.error,
            "message": self.message,
            "t": self.t,
            "domain": self.domain,
            "max_torque": finite_or_none(self.max_torque),
        }


@dataclass(frozen=True, eq=False)
class WalkTrace:
    """The walk sampled every ``sample_dt`` (plus each impact), for figures.

    Attributes:
        t: Times, s ``(K,)``.
        step: Index (0-based) of the step of each sample ``(K,)``.
        domain: Domain of each step ``(n,)``.
        x: Plant states ``(K, n_x)``.
        x_hat: Estimates ``(K, n_x)``.
        torso_euler: (yaw, roll, pitch) of the base body, rad ``(K, 3)``.
        torso_euler_rate: Their rates, rad/s ``(K, 3)``.
        com: Centre of mass in the world (the first stance foot at the origin), m ``(K, 3)``.
        feet: World position of each step's stance foot, m ``(n + 1, 3)`` (the last: the
            stance foot after the last impact).
    """

    t: Array
    step: Array
    domain: tuple[str, ...]
    x: Array
    x_hat: Array
    torso_euler: Array
    torso_euler_rate: Array
    com: Array
    feet: Array


@dataclass(frozen=True, eq=False)
class WalkResult:
    """One walk and its metrics (see the module docstring for the definitions).

    Attributes:
        name: Experiment name.
        model: Model name.
        steps_requested: Steps asked for.
        failure: ``None`` if every step completed.
        domains: Domain at each step start ``(n + 1,)``.
        t_starts: Time of each step start, s ``(n + 1,)``.
        x_starts: Plant state at each step start ``(n + 1, n_x)``.
        x_hat_starts: Estimate at each step start ``(n + 1, n_x)``.
        distance: Distance to the orbit at each step start ``(n + 1,)``.
        distance_modulo_yaw: The same without yaw and its rate (``None``: no yaw).
        estimation_error: ``|x - x_hat|_2`` at each step start ``(n + 1,)``.
        estimation_error_modulo_yaw: The same without yaw and its rate (``None``: no yaw).
        yaw_estimation_error: ``qz - qz_hat`` at each step start, rad (``None``: no yaw).
        heading: Stride-averaged torso yaw at each step start, rad ``(n + 1,)``.
        modulo_yaw: Whether the ``final_*`` metrics are modulo yaw.
        push: The push, if any; ``push_window`` its actual ``(t_on, t_off)``, s.
        metrics: The experiment's own metrics (plain JSON values).
        trace: The sampled walk.
        physical: ``peak_torque`` (N m, the steps' ``max_torque``), ``orbit_peak_torque``,
            ``peak_torque_ratio``, ``peak_friction_ratio`` (``|F_t| / F_n``),
            ``min_normal_force`` (N), ``min_clearance`` (m, mid-swing) of the completed
            steps, ``peak_beta`` (rad, the event update's largest correction, or ``None``).
    """

    name: str
    model: str
    steps_requested: int
    failure: Failure | None
    domains: tuple[str, ...]
    t_starts: Array
    x_starts: Array
    x_hat_starts: Array
    distance: Array
    distance_modulo_yaw: Array | None
    estimation_error: Array
    estimation_error_modulo_yaw: Array | None
    yaw_estimation_error: Array | None
    heading: Array
    modulo_yaw: bool
    push: Push | None = None
    push_window: tuple[float, float] | None = None
    metrics: Mapping[str, Any] = field(default_factory=dict)
    trace: WalkTrace | None = field(default=None, repr=False)
    physical: Mapping[str, Any] = field(default_factory=dict)

    @property
    def survived(self) -> bool:
        """Every requested step completed."""
        return self.failure is None

    @property
    def steps(self) -> int:
        """Completed steps (impacts)."""
        return len(self.t_starts) - 1

    def distances(self) -> Array:
        """Distance to the orbit per step start as the ``final_*`` metrics measure it."""
        if self.modulo_yaw and self.distance_modulo_yaw is not None:
            return self.distance_modulo_yaw
        return self.distance

    def estimation_errors(self) -> Array:
        """Estimation error per step start as the ``final_*`` metrics measure it."""
        if self.modulo_yaw and self.estimation_error_modulo_yaw is not None:
            return self.estimation_error_modulo_yaw
        return self.estimation_error

    @property
    def final_distance(self) -> float:
        """Distance to the orbit after the last completed impact."""
        return float(self.distances()[-1])

    @property
    def final_estimation_error(self) -> float:
        """Estimation error after the last completed impact."""
        return float(self.estimation_errors()[-1])

    def to_json(self) -> dict[str, Any]:
        """The metrics as plain JSON (``nan`` as ``null``)."""
        out: dict[str, Any] = {
            "survived": self.survived,
            "steps": self.steps,
            "steps_requested": self.steps_requested,
            "final_distance": finite_or_none(self.final_distance),
            "final_estimation_error": finite_or_none(self.final_estimation_error),
            "modulo_yaw": bool(self.modulo_yaw and self.distance_modulo_yaw is not None),
            "failure": None if self.failure is None else self.failure.to_json(),
            "distance_per_step": _nums(self.distances()),
            "estimation_error_per_step": _nums(self.estimation_errors()),
        }
        if self.yaw_estimation_error is not None:
            out["yaw_estimation_error_per_step"] = _nums(self.yaw_estimation_error)
            out["heading_per_step"] = _nums(self.heading)
        if self.push is not None:
            out["push"] = self.push.to_json()
            out["push_window"] = None if self.push_window is None else list(self.push_window)
        out["physical"] = {
            k: v if v is None else finite_or_none(float(v)) for k, v in self.physical.items()
        }
        out.update(self.metrics)
        return out


def _nums(a: Array) -> list[float | None]:
    return [finite_or_none(float(v)) for v in a]


# ---------------------------------------------------------------------- model helpers
def yaw_coordinate(model: GeneratedModel, q: Any | None = None) -> int | None:
    """Index of the coordinate that turns every body about the world vertical, or ``None``.

    Tested numerically at ``q`` (default: zeros): a small change of the coordinate must
    change every body's yaw by the same amount and no roll or pitch (planar models have
    no such coordinate).
    """
    if int(model.meta.get("dimension", 3)) != 3:
        return None
    q0 = np.zeros(model.n_q) if q is None else np.asarray(q, dtype=float)
    base = model.body_euler(q0)
    delta = 1e-4
    for name in model.meta.get("base_coordinates", []):
        i = model.coordinates.index(name)
        q1 = q0.copy()
        q1[i] += delta
        moved = model.body_euler(q1)
        change = np.array([moved[b] - base[b] for b in model.bodies])
        if np.allclose(change[:, 0], delta, atol=1e-9) and np.allclose(
            change[:, 1:], 0.0, atol=1e-9
        ):
            return i
    return None


def orbit_start_states(model: GeneratedModel, orbit: ClosedLoopOrbit) -> dict[str, Array]:
    """Post-impact orbit state at the start of every domain of the cycle.

    ``orbit.x0`` for the first domain; for a two-domain cycle the other follows from the
    stride mirror (``P(x) = S Delta(phi(x))`` on the orbit gives ``x*_next = S^-1 x0``).
    """
    cycle = domain_cycle(model, orbit.domain)
    states = {orbit.domain: np.array(orbit.x0, dtype=float)}
    if len(cycle) == 2:
        S = stride_mirror(model, orbit.domain)
        states[cycle[1]] = np.linalg.solve(S, orbit.x0)
    elif len(cycle) > 2:
        raise InvalidInput(
            f"{model.name}: orbit start states of a {len(cycle)}-domain cycle are not "
            "implemented (one or two domains)"
        )
    return states


def _trace_functions(model: GeneratedModel, domains: Sequence[str]) -> dict[str, ca.Function]:
    """Per domain ``(q, dq) -> (euler (3,), rate (3,), com (3,))``, compiled together.

    The base body's Euler angles (rad) and their rate (rad/s), and the centre of mass
    (m) relative to the stance foot. Compiled (``synth.control.compiled``) because a
    walk's trace has ~140 samples a step, and CasADi's SX interpreter takes ~7 us for
    each (0.2 s of a 100-stride walk); the compiled map takes ~0.3 us.
    """

    def build(domain: str) -> ca.Function:
        q = ca.SX.sym("q", model.n_q)
        dq = ca.SX.sym("dq", model.n_q)
        base = model.bodies.index(model.meta.get("base_body", model.bodies[0]))
        e = model.casadi["body_euler"](q)[base]
        com = model.casadi[f"com_{domain}"](q, dq)[0]
        rate = ca.mtimes(ca.jacobian(e, q), dq)
        return ca.Function(f"trace_{domain}", [q, dq], [e, rate, com])

    entries = [(f"trace_{d}", d, functools.partial(build, d)) for d in domains]
    compiled = compiled_functions(model, entries, Path(__file__))
    return dict(zip(domains, compiled, strict=True))


# ---------------------------------------------------------------------- the walk
def walk(
    model: GeneratedModel,
    observer: Observer,
    orbit: ClosedLoopOrbit,
    x0: Any,
    x_hat0: Any,
    *,
    steps: int,
    name: str = "walk",
    push: Push | None = None,
    settings: WalkSettings | None = None,
    update: EventUpdate | None = None,
) -> WalkResult:
    """Walk ``steps`` steps from ``(x0, x_hat0)`` at the start of ``orbit.domain``.

    Args:
        model: The generated model.
        observer: Any observer (its controller drives the plant from the estimate).
        orbit: The orbit the distances refer to (its domain is the first step's).
        x0: Initial plant state ``(n_x,)``.
        x_hat0: Initial estimate ``(n_x,)``.
        steps: Steps to walk (>= 1).
        name: Experiment name recorded in the result.
        push: An optional push during one step.
        settings: Integration and recording settings.
        update: Event-based updates of the virtual constraints, from the estimate at
            each step's start (:func:`synth.sim.hybrid.simulate_steps`); ``None``: the
            observer's continuous feedback only.

    Returns:
        The :class:`WalkResult`; a fall ends the walk with ``failure`` set.
    """
    cfg = settings or WalkSettings()
    if steps < 1:
        raise InvalidInput(f"{model.name}: steps must be >= 1, got {steps}")
    require_model(model, observer=observer, orbit=orbit)
    if push is not None:
        check_point(model, push.point)
    n_x = model.n_x
    x = np.concatenate([np.asarray(x0, dtype=float), np.asarray(x_hat0, dtype=float)])
    if x.shape != (2 * n_x,):
        raise InvalidInput(f"{model.name}: x0 and x_hat0 must have shape ({n_x},)")
    records: list[StepRecord] = []
    failure: Failure | None = None
    window: tuple[float, float] | None = None

    def pushes(k: int, t: float) -> list[Disturbance]:
        nonlocal window
        if push is None or k != push.step:
            return []
        T = orbit.step_time
        window = (t + push.onset * T, t + (push.onset + push.duration) * T)
        return [Disturbance(push.force, *window, push.point)]

    walked = simulate_steps(
        model, observer, orbit.domain, x, steps=steps, pushes=pushes,
        rtol=cfg.rtol, atol=cfg.atol, mu=cfg.mu, max_step_time=cfg.max_step_time,
        integrator=cfg.integrator, update=update,
    )  # fmt: skip
    try:
        for rec in walked:
            records.append(rec)
    except HybridSimulationError as exc:
        domain = records[-1].next_domain if records else orbit.domain
        failure = Failure(
            len(records) + 1, type(exc).__name__, str(exc), exc.t, domain,
            _torque(observer, domain, exc.x), None if exc.x is None else exc.x[:n_x],
        )  # fmt: skip
    if window is not None and push is not None:  # the push stops at the impact or a fall
        end = records[push.step - 1].t_impact if len(records) >= push.step else np.inf
        if failure is not None and failure.step == push.step:
            end = failure.t
        window = (window[0], float(min(window[1], end)))
    result = _result(model, orbit, x, records, steps, failure, name, push, window, cfg)
    return replace(result, physical=_physical(orbit, records))


def _physical(orbit: ClosedLoopOrbit, records: Sequence[Any]) -> dict[str, Any]:
    """Peak torque (the controller acts on the estimate) and contact extremes of the steps.

    ``peak_torque`` (N m) is the simulator's sampled ``StepRecord.max_torque`` (the
    contact checks' samples: the mesh, and every ``sample_dt`` inside longer steps);
    ``orbit_peak_torque`` is
    :attr:`~synth.gaits.orbit.ClosedLoopOrbit.peak_torque`, so their ratio says how much
    harder than the gait the walk pushed the motors. ``peak_beta`` (rad) is the largest
    ``|beta_i|`` of an event update's corrections (``None`` without one).
    """
    peak = max((r.max_torque for r in records), default=None)
    betas = [float(np.max(np.abs(r.beta), initial=0.0)) for r in records if r.beta is not None]
    orbit_peak = orbit.peak_torque
    return {
        "peak_torque": peak,
        "orbit_peak_torque": orbit_peak,
        "peak_torque_ratio": None if peak is None else peak / orbit_peak,
        "peak_friction_ratio": max((r.max_friction_ratio for r in records), default=None),
        "min_normal_force": min((r.min_normal_force for r in records), default=None),
        "min_clearance": min((r.min_clearance for r in records), default=None),
        "peak_beta": max(betas) if betas else None,
    }


def _torque(observer: Observer, domain: str, x: Array | None) -> float | None:
    """Largest feedback torque (N m) at an augmented state ``(x, x_hat)``; ``None`` if unknown."""
    n_x = observer.model.n_x
    if x is None or x.shape != (2 * n_x,) or not np.all(np.isfinite(x)):
        return None
    try:
        u = np.asarray(observer.controller.control(domain, x[n_x:]), dtype=float)
    except (ArithmeticError, ValueError, RuntimeError):  # singular at that state
        return float("inf")
    return float(np.max(np.abs(u))) if u.size else 0.0


def _result(
    model: GeneratedModel,
    orbit: ClosedLoopOrbit,
    x_init: Array,
    records: Sequence[Any],
    steps: int,
    failure: Failure | None,
    name: str,
    push: Push | None,
    window: tuple[float, float] | None,
    cfg: WalkSettings,
    metrics: Mapping[str, Any] | None = None,
) -> WalkResult:
    n_q, n_x = model.n_q, model.n_x
    refs = orbit_start_states(model, orbit)
    domains = [orbit.domain] + [r.next_domain for r in records]
    t_starts = [0.0] + [r.t_impact for r in records]
    xa = np.array([x_init] + [r.x_plus for r in records])
    xs, xh = xa[:, :n_x], xa[:, n_x:]
    ref = np.array([refs[d] for d in domains])
    yaw = yaw_coordinate(model, orbit.x0[:n_q])
    keep = np.ones(n_x, dtype=bool)
    if yaw is not None:
        keep[[yaw, n_q + yaw]] = False
    dist = np.linalg.norm(xs - ref, axis=1)
    err = np.linalg.norm(xs - xh, axis=1)
    trace = _trace(model, records, cfg.sample_dt)
    heading = _heading(model, orbit, records, trace)
    return WalkResult(
        name=name,
        model=model.name,
        steps_requested=steps,
        failure=failure,
        domains=tuple(domains),
        t_starts=np.array(t_starts),
        x_starts=xs,
        x_hat_starts=xh,
        distance=dist,
        distance_modulo_yaw=None if yaw is None else np.linalg.norm((xs - ref)[:, keep], axis=1),
        estimation_error=err,
        estimation_error_modulo_yaw=(
            None if yaw is None else np.linalg.norm((xs - xh)[:, keep], axis=1)
        ),
        yaw_estimation_error=None if yaw is None else xs[:, yaw] - xh[:, yaw],
        heading=heading,
        modulo_yaw=cfg.modulo_yaw,
        push=push,
        push_window=window,
        metrics=dict(metrics or {}),
        trace=trace,
    )


def _trace(model: GeneratedModel, records: Sequence[Any], dt: float) -> WalkTrace:
    n_q, n_x = model.n_q, model.n_x
    ts, xs, idx = [np.empty(0)], [np.empty((0, 2 * n_x))], [np.empty(0, dtype=int)]
    for i, rec in enumerate(records):
        t = np.append(np.arange(rec.t_start, rec.t_impact, dt), rec.t_impact)
        ts.append(t)
        xs.append(rec.trajectory(t).T)
        idx.append(np.full(t.size, i))
    t_all, x_all, step = np.concatenate(ts), np.concatenate(xs), np.concatenate(idx)
    # World positions: each impact moves the stance foot to where the swing foot landed.
    feet = [np.zeros(3)]
    for rec in records:
        meta = next(d for d in model.meta["domains"] if d["name"] == rec.domain)
        pts = model.points(rec.domain, rec.x_minus[:n_q])
        feet.append(feet[-1] + pts[meta["swing"]] - pts[meta["stance"]])
    euler, rate, com = (np.empty((t_all.size, 3)) for _ in range(3))
    domain_of = np.array([rec.domain for rec in records] or [""])[step]
    functions = _trace_functions(model, list(dict.fromkeys(rec.domain for rec in records)))
    for domain, function in functions.items():  # one mapped call a domain
        rows = np.flatnonzero(domain_of == domain)
        X = x_all[rows, :n_x].T
        mapped = function.map(rows.size)
        e, de, c = (np.array(v).T for v in mapped(X[:n_q], X[n_q:]))
        euler[rows], rate[rows] = e, de
        com[rows] = np.array(feet)[step[rows]] + c
    return WalkTrace(
        t=t_all,
        step=step,
        domain=tuple(r.domain for r in records),
        x=x_all[:, :n_x],
        x_hat=x_all[:, n_x:],
        torso_euler=euler,
        torso_euler_rate=rate,
        com=com,
        feet=np.array(feet),
    )


def _heading(
    model: GeneratedModel, orbit: ClosedLoopOrbit, records: Sequence[Any], trace: WalkTrace
) -> Array:
    """Stride-averaged torso yaw (rad) at each step start; nan before a full stride."""
    cycle = len(domain_cycle(model, orbit.domain))
    yaw = np.unwrap(trace.torso_euler[:, 0])
    integral, duration = [], []
    for i in range(len(records)):
        sel = trace.step == i
        integral.append(float(np.trapezoid(yaw[sel], trace.t[sel])))
        duration.append(records[i].duration)
    heading = np.full(len(records) + 1, np.nan)
    for k in range(cycle, len(records) + 1):
        heading[k] = sum(integral[k - cycle : k]) / sum(duration[k - cycle : k])
    return heading
