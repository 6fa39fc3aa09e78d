r"""Event-driven simulation of the hybrid model of a walking robot, open or closed loop.

The hybrid system of a :class:`~modelgen.runtime.GeneratedModel` is, per domain ``v``,

    x' = f_v(x) + g_v(x) u,        u = control(v, t, x)  (or no input),
    x+ = Delta_v(x-)               when the swing foot reaches the ground,

with ``x = (q, dq)``. :func:`simulate` integrates each domain with DOP853 (dense output),
finds the impact on the guard, applies ``model.impact`` (which already relabels into
the next domain's coordinates) and continues in ``model.next_domain(v)`` for the
requested number of steps, recording a :class:`~synth.sim.records.StepRecord` per step
(the value types of a run are in :mod:`synth.sim.records`; many runs on threads,
:func:`~synth.sim.batch.simulate_batch`, in :mod:`synth.sim.batch`).

This module is the event loop: the rules below (what an impact is, the hysteresis, how
events are located, which errors) are stated beside the code that implements them. Two
routes integrate a continuous phase, with the same steps up to round-off
(:mod:`synth.sim.routes`: ``solve_ivp`` calling the field from Python, the reference, and
scipy's DOP853 ported to C with the loop's field, :mod:`synth.sim.stepper`); one is
chosen per call, and everything here runs the same on both. The stance-foot contact
checks of a segment are :mod:`synth.sim.contact`'s.

The guard and how an impact is recognised
-----------------------------------------
``model.guard(v, x) = (s, sigma)`` is the swing-foot height normal to the ground and its
rate. An *impact* is a downward crossing ``s = 0, sigma < 0`` that satisfies both rules:

1. **Impact region.** The swing foot is ahead of the stance foot along the walking
   direction (+y of the model's ground frame) by more than ``min_step_length``: the
   switching surface ``S = {s = 0, swing foot in front}`` of Grizzle, Abba & Plestan
   (2001) and Westervelt et al. (2007). This excludes two crossings that are not
   impacts: (a) right after an impact the new swing foot is the old stance foot, still
   on the ground (``s = 0`` up to round-off) and *behind*; (b) straight-legged walkers
   (the compass) pass the swing foot through the ground near mid-stance -- with both
   legs together ``s = 0`` identically, so unless the stance leg is exactly normal to
   the ground when the legs cross, the swing foot passes below the ground just before
   (behind the stance foot) or just after (a little ahead) the crossing. Like Goswami,
   Thuilot & Espiau (1998) and McGeer (1990), this unavoidable scuffing of a kneeless
   model is ignored: such crossings are recorded in ``StepRecord.ground_crossings`` and
   the integration continues (``min_clearance`` shows the depth). Only a *downward*
   crossing can be an impact; the foot coming back up through the ground is never one.
2. **Minimum time.** Events within ``min_time`` of the start of the step are ignored
   (default 1 ms). We chose a minimum time over "the foot must first move up" because
   the post-impact ``s`` is zero only to round-off and its sign is arbitrary; rule 1
   already rejects these events for walking, rule 2 also covers ``min_step_length =
   None`` (no impact region, e.g. stepping in place).

Crossings are found by ``solve_ivp``'s event detection (sign change of ``s`` between
integrator steps, terminal; the compiled route tests the same signs in C and solves for
the root with solve_ivp's tolerances) and then located to ``EVENT_XTOL = 1e-13`` s by
Brent's method on ``s`` along the dense interpolant of that integrator step (the route's
:meth:`~synth.sim.routes.Route.event_root`: ``scipy.optimize.brentq``, or its C version
with the same convergence test), so the impact time does not depend on the output grid
or ``t_max_step``. A crossing that is not an impact stops the integration too, which
restarts there (from the dense interpolant) with the foot counted as *below* the ground:
it is *above* again, and downward crossings are watched again, only once ``s >
LIFT_OFF_HEIGHT = 1e-10`` m. This hysteresis keeps round-off from chattering where ``s``
is zero identically (compass legs together) and also applies at the start of a step: a
step that starts on the ground (``s <= LIFT_OFF_HEIGHT``, as after every impact) watches
for impacts only after lift-off.
Local minima of ``s`` (``sigma`` crossing zero upward, watched while above) are detected
the same way: they give the mid-step clearance exactly, catch tangential touches, and
catch a dip below the ground that starts and ends inside one integrator step (then the
downward crossing is located inside that step and treated as above).

Errors (one line, naming the model, domain and time; see :mod:`synth.errors`):
``GuardNotReached`` (no impact within ``max_step_time``), ``FootScuff`` (the swing foot
reaches the ground in the impact region with ``sigma >= 0``: a tangential touch within
``graze_tol``, or a touchdown with ``sigma > -min_impact_speed``), ``ContactInfeasible``
(stance-foot normal force negative, ``|F_t| > mu F_n``, or an impact impulse outside the
friction cone or not pushing), ``IntegrationFailed``.

Contact forces (and the torques, ``StepRecord.max_torque``) are sampled no further apart
than ``sample_dt`` on every segment, pushes included (:mod:`synth.sim.contact`).
Units: s, rad, m, N, N s. Shapes: ``x`` ``(n_x,)``, ``u`` ``(n_u,)``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.event import EventUpdate
from synth.control.feedback import Controller, require_model
from synth.errors import FootScuff, GuardNotReached, IntegrationFailed, InvalidInput
from synth.sim.contact import ContactCheck, ContactStatistics, contact_sample_times
from synth.sim.disturbance import Disturbance, check_point, push_forces, push_points, switch_times
from synth.sim.records import DenseTrajectory, Simulation, StepRecord
from synth.sim.routes import (
    INTEGRATORS,
    Control,
    GroundEvent,
    IntegrationSettings,
    PythonLoop,
    Route,
    VectorField,
    route_choice,
)

__all__ = [
    "EVENT_XTOL",
    "INTEGRATORS",
    "LIFT_OFF_HEIGHT",
    "Control",
    "VectorField",
    "contact_sample_times",
    "simulate",
    "simulate_steps",
    "swing_foot_ahead",
]

Array = np.ndarray

#: Absolute tolerance (s) of Brent's method on event times along the dense interpolant.
EVENT_XTOL = 1e-13
#: Hysteresis of the ground events (m): after a crossing of s = 0 that is not an impact,
#: the foot counts as above the ground again only once s > LIFT_OFF_HEIGHT; far above
#: the round-off of s (~1e-16 m), far below any physical clearance.
LIFT_OFF_HEIGHT = 1e-10
#: First offset (s) past a local minimum of s at which the integration restarts; grown
#: by factors of 10 (up to 1e-5 s) until sigma > 0 there.
_RESTART_SKIP = 1e-9
#: Safety bound on integration restarts within one step (ignored crossings and minima).
_MAX_SEGMENTS = 2000


# ---------------------------------------------------------------------- helpers
def _domain_meta(model: GeneratedModel, domain: str) -> dict[str, Any]:
    for d in model.meta["domains"]:
        if d["name"] == domain:
            return dict(d)
    raise InvalidInput(f"{model.name}: unknown domain {domain!r} (have {list(model.domains)})")


def swing_foot_ahead(model: GeneratedModel, domain: str, x: Any) -> float:
    """Distance (m) of the swing foot ahead of the stance foot along the walking axis +y.

    Args:
        model: A ``GeneratedModel``.
        domain: The domain (names its stance and swing points).
        x: State ``(n_x,)`` (only ``q`` is used).
    """
    d = _domain_meta(model, domain)
    pts = model.points(domain, np.asarray(x, dtype=float)[: model.n_q])
    return float(pts[d["swing"]][1] - pts[d["stance"]][1])


def _root(
    f: Callable[[float], float], solve: Callable[[float, float], float], a: float, b: float,
    guess: float,
) -> float:  # fmt: skip
    """Root of ``f`` on ``[a, b]`` near ``guess``.

    The narrowest of a few growing brackets around ``guess`` with a sign change, solved
    by ``solve(lo, hi)`` (Brent's method to ``EVENT_XTOL``).
    """
    for delta in (1e-10, 1e-8, 1e-6, 1e-4, 1e-2, np.inf):
        lo, hi = max(a, guess - delta), min(b, guess + delta)
        flo, fhi = f(lo), f(hi)
        if flo == 0.0:
            return lo
        if fhi == 0.0:
            return hi
        if flo * fhi < 0.0:
            return solve(lo, hi)
    return guess  # no sign change visible on the interpolant: keep solve_ivp's estimate


@dataclass
class _Options:
    control: Control | None
    vector_field: VectorField | None
    p: Any
    #: The route of a domain's step (:func:`synth.sim.routes.route_choice`).
    route: Callable[[PythonLoop], Route]
    max_step_time: float
    mu: float | None
    min_step_length: float | None
    min_time: float
    min_impact_speed: float
    graze_tol: float
    sample_dt: float | None
    disturbances: tuple[Disturbance, ...]


class _StepSimulator:
    """Integrates one domain from a start state to its impact (see the module docstring)."""

    def __init__(self, model: GeneratedModel, domain: str, opts: _Options) -> None:
        self.model, self.domain, self.o = model, domain, opts
        points = push_points(opts.disturbances)
        loop = PythonLoop(model, domain, opts.control, opts.vector_field, opts.p, points)
        self.route, self.points = opts.route(loop), points
        self.guard = self.route.guard
        self.contact = ContactCheck(self.route, loop, opts.mu, opts.sample_dt, EVENT_XTOL)

    def ahead(self, x: Array) -> bool:
        if self.o.min_step_length is None:
            return True
        return swing_foot_ahead(self.model, self.domain, x) > self.o.min_step_length

    def fail(self, cls: type, t: float, problem: str, x: Any = None) -> Exception:
        error: Exception = cls(self.model.name, self.domain, t, problem, x)
        return error

    # -- one step
    def run(self, t_start: float, x_start: Array) -> StepRecord:
        o, guard = self.o, self.guard

        # Event functions. "above" mode (the swing foot is known to be above the ground):
        # downward crossings of s = 0 (exact, candidate impacts) and local minima of s.
        # "below" mode (after a crossing that was not an impact, or at a start on the
        # ground): only the return above s = LIFT_OFF_HEIGHT. The hysteresis keeps
        # round-off in s (e.g. s = 0 identically with the legs together) from chattering.
        ev_down = GroundEvent(guard, 0, 0.0, -1)
        ev_min = GroundEvent(guard, 1, 0.0, 1)
        ev_up = GroundEvent(guard, 0, LIFT_OFF_HEIGHT, 1)

        t_end = t_start + o.max_step_time
        t_seg, x_seg = t_start, np.array(x_start, dtype=float)
        above = guard(x_seg)[0] > LIFT_OFF_HEIGHT
        pieces: list[tuple[float, float, Any]] = []
        mesh: list[float] = []
        crossings: list[float] = []
        minima: list[tuple[float, float]] = []
        stats = ContactStatistics()

        switches = [t for t in switch_times(o.disturbances) if t_start < t < t_end]
        for _ in range(_MAX_SEGMENTS):
            events = (ev_down, ev_min) if above else (ev_up,)
            # a segment never straddles a push switch: the field is smooth inside it
            t_stop = min([t for t in switches if t > t_seg] + [t_end])
            forces = push_forces(o.disturbances, self.points, 0.5 * (t_seg + t_stop))
            sol = self.route.segment(t_seg, t_stop, x_seg, events, above, forces)
            t_last = float(sol.t[-1])
            if sol.status < 0:
                self.contact.before_failure(
                    t_seg, t_last, x_seg, events, above, t_start, stats, forces
                )
                raise self.fail(IntegrationFailed, t_last, f"integrator: {sol.message}", sol.y_last)
            mesh.extend(sol.t)
            if sol.status == 0 and t_stop < t_end:  # at a push switch: go on from there
                self.contact.check(sol.sol, t_seg, t_last, t_start, stats, forces)
                pieces.append((t_seg, t_last, sol.sol))
                t_seg, x_seg = t_last, np.asarray(sol.y_last, dtype=float)
                continue
            if sol.status == 0:
                self.contact.check(sol.sol, t_seg, t_last, t_start, stats, forces)
                raise self.fail(
                    GuardNotReached,
                    t_last,
                    f"no impact within max_step_time = {o.max_step_time:g} s of the step "
                    f"start at t = {t_start:.9g} s (swing-foot height "
                    f"{guard(sol.y_last)[0]:.4g} m)",
                    sol.y_last,
                )
            interp = sol.last
            lo_step, hi_step = float(interp.t_min), float(interp.t_max)
            hits = [(float(te[0]), k) for k, te in enumerate(sol.t_events) if te.size]
            t_hit, k = min(hits)
            ev = events[k]

            s_of = functools.partial(self.route.event_value, interp, ev_down)
            root = _root(
                functools.partial(self.route.event_value, interp, ev),
                functools.partial(self.route.event_root, interp, ev, xtol=EVENT_XTOL, maxiter=200),
                lo_step, hi_step, t_hit,
            )  # fmt: skip
            candidate: float | None = None  # a downward crossing of s = 0
            grazing = False
            t_next = root
            if ev is ev_up:
                crossings.append(root)  # the foot is back above the ground
                above = True
            elif ev is ev_down:
                candidate = root
            else:  # local minimum of s
                s_min = s_of(root)
                minima.append((root, s_min))
                if s_min < 0.0 < s_of(lo_step):
                    # A dip below the ground that began inside this integrator step: its
                    # downward crossing was invisible at the step ends; locate it.
                    candidate = self.route.event_root(interp, ev_down, lo_step, root, EVENT_XTOL)
                else:
                    grazing = (
                        abs(s_min) <= o.graze_tol
                        and root - t_start > o.min_time
                        and self.ahead(interp(root))
                    )
                # restart where sigma > 0 again (past the minimum)
                skip = _RESTART_SKIP
                t_next = min(root + skip, hi_step)
                while (
                    skip < 1e-5
                    and self.route.event_value(interp, ev_min, t_next) <= 0.0
                    and (t_next < hi_step)
                ):
                    skip *= 10.0
                    t_next = min(root + skip, hi_step)
            impact = (
                candidate is not None
                and candidate - t_start > o.min_time
                and self.ahead(interp(candidate))
            )
            end = candidate if impact and candidate is not None else root
            self.contact.check(sol.sol, t_seg, end, t_start, stats, forces)  # earliest error first
            if impact and candidate is not None:
                pieces.append((t_seg, candidate, sol.sol))
                return self.finish(
                    t_start, x_start, candidate, interp(candidate), pieces, mesh, crossings,
                    minima, stats,
                )  # fmt: skip
            if grazing:
                raise self.fail(
                    FootScuff,
                    root,
                    f"swing foot touches the ground tangentially (height {minima[-1][1]:.3g} "
                    f"m, sigma = 0) ahead of the stance foot: no transversal impact",
                    interp(root),
                )
            if candidate is not None:
                crossings.append(candidate)  # not an impact: the foot is below the ground
                above = False
            pieces.append((t_seg, t_next, sol.sol))
            t_seg, x_seg = t_next, np.asarray(interp(t_next), dtype=float)
        raise self.fail(
            IntegrationFailed,
            t_seg,
            f"more than {_MAX_SEGMENTS} ground events in one step (chattering guard?)",
            x_seg,
        )

    def finish(
        self,
        t_start: float,
        x_start: Array,
        t_imp: float,
        x_minus: Array,
        pieces: list[tuple[float, float, Any]],
        mesh: list[float],
        crossings: list[float],
        minima: list[tuple[float, float]],
        stats: ContactStatistics,
    ) -> StepRecord:
        o, model, domain = self.o, self.model, self.domain
        sigma_m = self.guard(x_minus)[1]
        if sigma_m > -o.min_impact_speed:
            raise self.fail(
                FootScuff,
                t_imp,
                f"swing foot reaches the ground with sigma = {sigma_m:.3g} m/s >= "
                f"-min_impact_speed = {-o.min_impact_speed:.3g} m/s: grazing, not an impact",
                x_minus,
            )
        x_plus, impulse = model.impact(domain, x_minus[: model.n_x])
        if x_minus.size > model.n_x:  # augmented state: the estimate is reset too (eq. 5)
            x_plus = np.concatenate([x_plus, model.impact(domain, x_minus[model.n_x :])[0]])
        impulse = np.asarray(impulse, dtype=float)
        self.contact.check_impulse(impulse, t_imp, x_minus)
        T = t_imp - t_start
        lo, hi = t_start + 0.25 * T, t_start + 0.75 * T
        trajectory = DenseTrajectory(pieces, mesh)
        # The window's minimum is at a located local minimum or at an edge: both exact,
        # so the clearance does not depend on the integrator's mesh (samples only add
        # values above it).
        edges = [float(self.guard(trajectory(t))[0]) for t in (lo, hi)]
        s_mid = [s for t, s in stats.heights if lo <= t <= hi] + [
            s for t, s in minima if lo <= t <= hi
        ]
        min_clearance = min(s_mid + edges)
        return StepRecord(
            domain=domain,
            next_domain=model.next_domain(domain),
            t_start=float(t_start),
            t_impact=float(t_imp),
            x_start=np.array(x_start, dtype=float),
            x_minus=np.array(x_minus, dtype=float),
            x_plus=np.asarray(x_plus, dtype=float).copy(),
            impulse=impulse,
            sigma_minus=float(sigma_m),
            min_normal_force=float(stats.min_normal_force),
            max_friction_ratio=float(stats.max_friction_ratio),
            max_torque=float(stats.max_torque),
            min_clearance=float(min_clearance),
            ground_crossings=tuple(crossings),
            trajectory=trajectory,
        )


# ---------------------------------------------------------------------- public API
def simulate(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x0: Any,
    *,
    control: Control | None = None,
    vector_field: VectorField | None = None,
    p: Any = None,
    steps: int = 1,
    t0: float = 0.0,
    t_max_step: float = 0.01,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_step_time: float = 5.0,
    mu: float | None = None,
    min_step_length: float | None = 0.01,
    min_time: float = 1e-3,
    min_impact_speed: float = 1e-4,
    graze_tol: float = 1e-9,
    sample_dt: float | None = 2e-3,
    integrator: str = "auto",
    disturbances: Sequence[Disturbance] = (),
) -> Simulation:
    """Simulate ``steps`` impacts of the hybrid model from ``x0`` in ``domain``.

    Args:
        model: A ``modelgen.runtime.GeneratedModel``.
        controller: A :class:`~synth.control.feedback.Controller` giving
            ``control`` and ``vector_field`` (a ``VirtualConstraintController``, an
            ``Observer`` for ``(x, x_hat)`` states), or ``None`` (unforced model, or the
            explicit ``control`` / ``vector_field`` below, which override the
            controller's).
        domain: Domain of the first step.
        x0: Initial state ``(n_x,)`` in ``domain``'s coordinates (rad, rad/s).
        control: Closed-loop input ``control(domain, t, x) -> u`` ``(n_u,)`` N m, or
            ``None`` for the open-loop (unforced) model; also used for the contact forces.
        vector_field: Closed-loop field ``(domain, t, x) -> dx`` integrated instead of
            ``model.dynamics`` with ``control`` (e.g. a compiled closed loop, one call a
            stage); it must agree with ``control``. With a vector field the state may be
            augmented, ``x = (x_plant, x_hat)`` ``(2 n_x,)``: guard and contact forces
            use the plant part, and the impact map resets both (paper eq. 5).
        p: Parameters ``(slope,)`` rad of the unforced model or of the plant an explicit
            ``control`` / ``vector_field`` drives; ``None`` for the model's default. With
            a controller the plant's parameters are the controller's own (its
            ``simulation_options``' ``p``), the same on both routes, and ``p`` must be
            ``None``.
        steps: Number of impacts to simulate (>= 1).
        t0: Initial time, s.
        t_max_step: Largest integrator step, s (``solve_ivp``'s ``max_step``); bounds how
            much of ``s(t)`` one step can hide between its ends.
        rtol: Relative tolerance of DOP853.
        atol: Absolute tolerance of DOP853 (rad, rad/s).
        max_step_time: Longest allowed step, s; ``GuardNotReached`` beyond it.
        mu: Friction coefficient of the stance foot; ``None`` = friction not checked.
        min_step_length: The swing foot must be ahead of the stance foot along +y by more
            than this (m) for a crossing of ``s = 0`` to be an impact; ``None`` = any
            position.
        min_time: Events within this time (s) of a step's start are ignored.
        min_impact_speed: An impact needs ``sigma < -min_impact_speed`` (m/s); slower
            touchdowns raise ``FootScuff`` (grazing contact: the Poincare map is not
            smooth there).
        graze_tol: A local minimum of the swing-foot height within this distance (m) of
            the ground, in the impact region, is a tangential touch (``FootScuff``).
        sample_dt: Largest gap (s) between the samples of the contact checks and
            statistics: the integrator's mesh, and a uniform grid of this spacing inside
            the steps longer than it; ``None`` = mesh only.
        integrator: The route, :data:`INTEGRATORS` (:func:`synth.sim.routes.route_choice`):
            ``"scipy"`` (the reference), ``"compiled"`` (a ``VirtualConstraintController``,
            an ``Observer`` or no feedback, and nothing explicit) or ``"auto"``.
        disturbances: External pushes (:class:`~synth.sim.disturbance.Disturbance`,
            absolute times) on the plant, on either route; the integration stops and
            restarts at each switch. The contact checks include them: the accelerations
            carry the pushes, and the ground reaction excludes their force.

    Returns:
        A :class:`Simulation` with one :class:`StepRecord` per impact.

    Raises:
        GuardNotReached: No impact within ``max_step_time``.
        FootScuff: Tangential or grazing touchdown in the impact region.
        ContactInfeasible: Negative normal force, friction exceeded, or a bad impulse.
        IntegrationFailed: The integrator failed.
        InvalidInput: Bad input, e.g. ``p`` beside a controller.
    """
    if steps < 1:
        raise InvalidInput(f"steps must be >= 1, got {steps}")
    require_model(model, controller=controller)
    if controller is not None and p is not None:
        raise InvalidInput(
            f"{model.name}: simulate(p=...) sets the unforced model's parameters; a "
            f"{type(controller).__name__} carries the plant's (build it with p=...)"
        )
    pushes = tuple(disturbances)
    for push in pushes:  # bad input is reported before anything runs
        check_point(model, push.point)
    route = route_choice(
        model, controller, domain, integrator,
        explicit=control is not None or vector_field is not None, p=p,
        push_points=push_points(pushes),
        settings=IntegrationSettings(rtol=rtol, atol=atol, max_step=t_max_step),
    )  # fmt: skip
    if controller is not None:  # explicit callables override the controller's own
        feedback = controller.simulation_options()
        control = feedback["control"] if control is None else control
        vector_field = feedback["vector_field"] if vector_field is None else vector_field
        p = feedback.get("p")  # the plant's parameters, as the compiled loop's
    x = np.asarray(x0, dtype=float)
    sizes = (model.n_x, 2 * model.n_x) if vector_field is not None else (model.n_x,)
    if x.shape not in [(k,) for k in sizes]:
        raise InvalidInput(f"{model.name}: x0 must have shape ({model.n_x},), got {x.shape}")
    _domain_meta(model, domain)
    opts = _Options(
        control=control,
        vector_field=vector_field,
        p=p,
        route=route,
        max_step_time=max_step_time,
        mu=mu,
        min_step_length=min_step_length,
        min_time=min_time,
        min_impact_speed=min_impact_speed,
        graze_tol=graze_tol,
        sample_dt=sample_dt,
        disturbances=pushes,
    )
    records: list[StepRecord] = []
    t = float(t0)
    for _ in range(steps):
        rec = _StepSimulator(model, domain, opts).run(t, x)
        records.append(rec)
        domain, x, t = rec.next_domain, rec.x_plus, rec.t_impact
    return Simulation(steps=tuple(records), domain=domain, x=x, t=t)


def simulate_steps(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x0: Any,
    *,
    steps: int,
    t0: float = 0.0,
    pushes: Callable[[int, float], Sequence[Disturbance]] | None = None,
    update: EventUpdate | None = None,
    **options: Any,
) -> Iterator[StepRecord]:
    """Walk ``steps`` steps one at a time, yielding each step's record as it ends.

    The walk experiments need what happened up to a fall and pushes placed relative to
    a step's start, which is only known once the previous step has ended; this is the one
    loop that carries domain, state and time from step to step for them.

    Args:
        model: As :func:`simulate`.
        controller: As :func:`simulate`.
        domain: Domain of the first step.
        x0: State at the first step's start, as :func:`simulate`'s ``x0``.
        steps: Steps to walk (>= 1).
        t0: Time of the first step's start, s.
        pushes: ``pushes(k, t_start)`` -> the disturbances of step ``k`` (1-based) that
            starts at ``t_start`` s (absolute times); ``None``: no pushes.
        update: Event-based updates of the virtual constraints: at each step's start the
            step runs ``update.for_step(controller, domain, x)`` (the controller's or the
            observer's curve corrected from the state or the estimate), and its record
            carries the ``beta`` used. ``None``: the controller as given. It is applied
            above the integration, so both routes run the same corrected feedback.
        options: The other keyword arguments of :func:`simulate` (``rtol``, ``mu``, ...).

    Yields:
        One :class:`StepRecord` per impact, in order.

    Raises:
        InvalidInput: ``steps < 1`` (at the call, not at the first iteration).
        HybridSimulationError: From the iteration, when a step fails (the records of the
            steps before it have been yielded).
    """
    if steps < 1:
        raise InvalidInput(f"steps must be >= 1, got {steps}")

    def walk(domain: str, x: np.ndarray, t: float) -> Iterator[StepRecord]:
        for k in range(1, steps + 1):
            disturbances = () if pushes is None else tuple(pushes(k, t))
            feedback, beta = (
                (controller, None) if update is None else update.for_step(controller, domain, x)
            )
            rec = simulate(
                model, feedback, domain, x, steps=1, t0=t, disturbances=disturbances, **options
            ).steps[0]
            if beta is not None:
                rec = replace(rec, beta=beta)
            yield rec
            domain, x, t = rec.next_domain, rec.x_plus, rec.t_impact

    return walk(domain, np.asarray(x0, dtype=float), float(t0))
