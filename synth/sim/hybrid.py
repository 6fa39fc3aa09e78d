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

Why one long module: it is one event loop, and the rules below (what an impact is, the
hysteresis, how events are located, which errors) are stated beside the code that
implements them, which both integration routes share.

Two routes integrate a continuous phase, with the same steps up to round-off: the
compiled one (:mod:`synth.sim.stepper`: scipy's DOP853 ported to C with the loop's field,
one C call per segment, contact samples probed in one batch) and the reference,
``scipy.integrate.solve_ivp`` calling the field from Python. Everything below (events,
their location, impacts, checks, errors) is this module's Python, shared by both.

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
   (behind the stance foot) or just after (at most a few cm ahead) the crossing: 3.6 mm
   deep for 0.09 s in the stable 3 deg compass gait, 0.09 mm in the unstable one. Like
   Goswami, Thuilot & Espiau (1998) and McGeer (1990), this unavoidable scuffing of a
   kneeless model is ignored: such crossings are recorded in
   ``StepRecord.ground_crossings`` and the integration continues (``min_clearance``
   shows the depth). Only a *downward* crossing can be an impact; the foot coming back
   up through the ground is never one.
2. **Minimum time.** Events within ``min_time`` of the start of the step are ignored
   (default 1 ms). We chose a minimum time over "the foot must first move up" because
   the post-impact ``s`` is zero only to round-off and its sign is arbitrary; rule 1
   already rejects these events for walking, rule 2 also covers ``min_step_length =
   None`` (no impact region, e.g. stepping in place).

Crossings are found by ``solve_ivp``'s event detection (sign change of ``s`` between
integrator steps, terminal; the compiled route tests the same signs in C and solves for
the root with solve_ivp's tolerances) and then located to ``EVENT_XTOL = 1e-13`` s by
Brent's method on ``s`` along the dense interpolant of that integrator step
(``scipy.optimize.brentq``; on the compiled route the stepper's C version with the same
convergence test, :meth:`synth.sim.stepper.CompiledLoop.event_root`), so the impact time
does not depend on the output grid or ``t_max_step``. A crossing that
is not an impact stops the integration too, which restarts there (from the dense
interpolant) with the foot counted as *below* the ground: it is *above* again, and
downward crossings are watched again, only once ``s > LIFT_OFF_HEIGHT = 1e-10`` m. This
hysteresis keeps round-off from chattering where ``s`` is zero identically (compass legs
together) and also applies at the start of a step: a step that starts on the ground
(``s <= LIFT_OFF_HEIGHT``, as after every impact) watches for impacts only after lift-off.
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

Contact forces (and the torques, ``StepRecord.max_torque``) are sampled at the
integrator's mesh points and, inside the steps longer than ``sample_dt``, on the dense
output at a uniform grid of that spacing: no two samples are further apart than
``sample_dt``. The first violation is located by ``brentq`` between samples.
Units: s, rad, m, N, N s. Shapes: ``x`` ``(n_x,)``, ``u`` ``(n_u,)``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from modelgen.runtime import GeneratedModel
from synth.control.feedback import Controller, require_model
from synth.errors import (
    ContactInfeasible,
    FootScuff,
    GuardNotReached,
    IntegrationFailed,
    InvalidInput,
    SynthError,
)
from synth.sim.disturbance import (
    Disturbance,
    check_point,
    push_acceleration,
    push_forces,
    push_points,
    switch_times,
)
from synth.sim.records import DenseTrajectory, Simulation, StepRecord
from synth.sim.stepper import EVENT, STEP_TOO_SMALL, compiled_loop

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
#: The routes of :func:`simulate` (its ``integrator``).
INTEGRATORS = ("auto", "compiled", "scipy")
#: Closed-loop input: ``control(domain, t, x) -> u`` (``(n_u,)``, N m) or ``None`` (no input).
Control = Callable[[str, float, Array], Any]
#: A compiled closed-loop field ``(domain, t, x) -> dx``, used instead of the model's
#: dynamics plus ``control`` when given (``control`` still gives the contact forces).
VectorField = Callable[[str, float, Array], Array]

#: Absolute tolerance (s) of Brent's method on event times along the dense interpolant.
EVENT_XTOL = 1e-13
#: solve_ivp's own event tolerance (xtol = rtol = 4 EPS), used the same way on the
#: compiled route before the refinement to ``EVENT_XTOL``.
SCIPY_EVENT_TOL = 4 * float(np.finfo(float).eps)
#: Hysteresis of the ground events (m): after a crossing of s = 0 that is not an impact,
#: the foot counts as above the ground again only once s > LIFT_OFF_HEIGHT; far above
#: the round-off of s (~1e-16 m), far below any physical clearance.
LIFT_OFF_HEIGHT = 1e-10
#: First offset (s) past a local minimum of s at which the integration restarts; grown
#: by factors of 10 (up to 1e-5 s) until sigma > 0 there.
_RESTART_SKIP = 1e-9
#: Safety bound on integration restarts within one step (ignored crossings and minima).
_MAX_SEGMENTS = 2000
#: Fractions of a segment whose integrator failed that are integrated again, in turn,
#: for the contact check the failure skipped (:meth:`_StepSimulator.contact_before_failure`).
FAILED_SEGMENT_FRACTIONS = (0.99, 0.9, 0.5)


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


class _Guard:
    """``model.guard`` with a one-entry cache (solve_ivp calls each event separately)."""

    def __init__(self, model: GeneratedModel, domain: str) -> None:
        self.model, self.domain = model, domain
        self._key: bytes | None = None
        self._val = (0.0, 0.0)

    def __call__(self, x: Array) -> tuple[float, float]:
        plant = np.asarray(x, dtype=float)[: self.model.n_x]  # augmented: (x, x_hat)
        key = plant.tobytes()
        if key != self._key:
            self._val = self.model.guard(self.domain, plant)
            self._key = key
        return self._val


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


@dataclass(frozen=True)
class _GroundEvent:
    """A ground event ``guard(x)[which] - offset`` (``which`` 0: s, 1: sigma).

    Terminal, crossing in ``direction``: a ``solve_ivp`` event, and what the compiled
    route's C root finder needs to evaluate it itself.
    """

    guard: Callable[[Array], tuple[float, float]]
    which: int
    offset: float
    direction: int
    terminal: bool = True

    def __call__(self, t: float, x: Array) -> float:
        return self.guard(x)[self.which] - self.offset


@dataclass
class _Options:
    control: Control | None
    vector_field: VectorField | None
    p: Any
    t_max_step: float
    rtol: float
    atol: float
    max_step_time: float
    mu: float | None
    min_step_length: float | None
    min_time: float
    min_impact_speed: float
    graze_tol: float
    sample_dt: float | None
    #: Compiled stepper of a domain (``None``: the scipy route).
    loop: Callable[[str], Any] | None
    disturbances: tuple[Disturbance, ...]


@dataclass(frozen=True)
class _Segment:
    """One integration segment, from either route: what :meth:`_StepSimulator.run` reads.

    ``t``: mesh (step starts, then the time reached); ``sol``: callable dense output
    with ``ts``; ``last``: the dense output of the last step (``t_min``, ``t_max``).
    """

    status: int  # 0 end reached, 1 terminal event, < 0 failure
    message: str
    t: Array
    y_last: Array
    t_events: list[Array]
    sol: Any
    last: Any


def contact_sample_times(
    mesh: Array, a: float, b: float, t0: float, sample_dt: float | None
) -> Array:
    """Sorted times (s) of the contact checks on ``[a, b]`` of a step that began at ``t0``.

    ``mesh`` ``(k,)``: the integrator's mesh (step starts, then the last time reached).
    The samples are ``a``, ``b``, the mesh inside, and the grid ``t0 + j sample_dt``
    inside the mesh intervals longer than ``sample_dt`` (elsewhere the mesh is denser),
    so no gap exceeds ``sample_dt``; ``None``: the mesh and the ends only.
    """
    parts = [mesh[(mesh >= a) & (mesh <= b)], np.array([a, b], dtype=float)]
    if sample_dt is not None and mesh.size > 1:
        k0 = int(np.ceil((a - t0) / sample_dt))
        k1 = int(np.floor((b - t0) / sample_dt))
        grid = t0 + np.arange(max(k0, 0), k1 + 1) * sample_dt
        j = np.clip(np.searchsorted(mesh, grid, side="right") - 1, 0, mesh.size - 2)
        parts.append(grid[mesh[j + 1] - mesh[j] > sample_dt])
    return np.unique(np.clip(np.concatenate(parts), a, b))


class _StepSimulator:
    """Integrates one domain from a start state to its impact (see the module docstring)."""

    def __init__(self, model: GeneratedModel, domain: str, opts: _Options) -> None:
        self.model, self.domain, self.o = model, domain, opts
        self.loop = None if opts.loop is None else opts.loop(domain)
        self.guard: Callable[[Array], tuple[float, float]] = (
            _Guard(model, domain) if self.loop is None else self.loop.guard
        )
        self.points = push_points(opts.disturbances)
        axes = list(model.meta.get("translation_axes", []))
        self.normal_axis = axes.index("z") if "z" in axes else len(axes) - 1

    # -- model pieces
    def u(self, t: float, x: Array) -> Any:
        return None if self.o.control is None else self.o.control(self.domain, t, x)

    def rhs(self, t: float, x: Array, forces: Array) -> Array:
        """Closed-loop field plus the push ``forces`` ``(3 k,)`` N on ``points``."""
        if self.o.vector_field is not None:
            dx = np.array(self.o.vector_field(self.domain, t, x), dtype=float)
        else:
            dx = np.asarray(self.model.dynamics(self.domain, x, self.u(t, x), self.o.p))
        if np.any(forces):
            n = self.model.n_q
            dx = dx.copy()
            dx[n : 2 * n] += push_acceleration(self.model, self.domain, x[:n], self.points, forces)
        return dx

    def ahead(self, x: Array) -> bool:
        if self.o.min_step_length is None:
            return True
        return swing_foot_ahead(self.model, self.domain, x) > self.o.min_step_length

    def contact(self, t: float, x: Array, forces: Array) -> tuple[float, float, float]:
        """(normal force N, tangential force magnitude N) on the stance foot, max |u| N m.

        Under push ``forces`` ``(3 k,)`` N the accelerations include the pushes and the
        ground reaction (Newton's law for the whole robot) excludes their total.
        """
        model, n = self.model, self.model.n_q
        u = self.u(t, x)
        if not np.any(forces):
            F = model.grf(self.domain, x[: model.n_x], u, self.o.p)
        else:
            q, dq = x[:n], x[n : 2 * n]
            ddq = model.ddq(self.domain, q, dq, u, self.o.p)
            ddq = ddq + push_acceleration(model, self.domain, q, self.points, forces)
            p = model.default_p if self.o.p is None else self.o.p
            F = np.asarray(model.casadi[f"grf_{self.domain}"](q, dq, ddq, p)).ravel()
            F = F - forces.reshape(-1, 3).sum(axis=0)
        torque = float(np.max(np.abs(u))) if u is not None and np.size(u) else 0.0
        return float(F[2]), float(np.hypot(F[0], F[1])), torque

    def fail(self, cls: type, t: float, problem: str, x: Any = None) -> Exception:
        error: Exception = cls(self.model.name, self.domain, t, problem, x)
        return error

    # -- one integration segment, by either route
    def segment(
        self,
        t_seg: float,
        t_end: float,
        x_seg: Array,
        events: tuple[Any, ...],
        above: bool,
        forces: Array,
    ) -> _Segment:
        o = self.o
        if self.loop is None:
            sol = solve_ivp(
                lambda t, x: self.rhs(t, x, forces),
                (t_seg, t_end),
                x_seg,
                method="DOP853",
                dense_output=True,
                events=events,
                rtol=o.rtol,
                atol=o.atol,
                max_step=o.t_max_step,
            )
            last = sol.sol.interpolants[-1] if sol.sol is not None else None
            return _Segment(
                sol.status, str(sol.message), sol.t, sol.y[:, -1], sol.t_events, sol.sol, last
            )
        seg = self.loop.integrate(
            t_seg, x_seg, t_end, rtol=o.rtol, atol=o.atol, max_step=o.t_max_step,
            mode=0 if above else 1, lift=LIFT_OFF_HEIGHT, forces=forces,
        )  # fmt: skip
        if seg.status < 0 or seg.steps is None:
            message = (
                "Required step size is less than spacing between numbers."
                if seg.status == STEP_TOO_SMALL
                else "closed-loop field evaluation failed (non-finite value)"
            )
            return _Segment(-1, message, np.array([seg.t]), seg.y, [], None, None)
        steps = seg.steps
        t_events = [np.empty(0) for _ in events]
        y_last = seg.y
        if seg.status == EVENT:
            # as solve_ivp: each active event's root on the last step's interpolant
            # (Brent's method, xtol = rtol = 4 EPS); the earliest ends the segment there.
            last = steps.last_step()
            roots = []
            for k in seg.active:
                root = self.event_root(
                    last, events[k], last.t_min, last.t_max, SCIPY_EVENT_TOL, SCIPY_EVENT_TOL
                )
                roots.append((root, k))
            t_hit, k_hit = min(roots)
            t_events[k_hit] = np.array([t_hit])
            steps.ts[-1] = t_hit
            y_last = last(t_hit)
        status = 1 if seg.status == EVENT else 0
        return _Segment(status, "", steps.ts, y_last, t_events, steps, steps.last_step())

    # -- ground events along one integrator step's dense output ``interp``
    def event_value(self, interp: Any, event: _GroundEvent, t: float) -> float:
        """``event`` at ``t`` (s) on ``interp``: in C on the compiled route."""
        if self.loop is not None:
            return float(self.loop.event_value(interp, event.which, event.offset, t))
        return float(event(t, interp(t)))

    def event_root(
        self, interp: Any, event: _GroundEvent, a: float, b: float, xtol: float,
        rtol: float = SCIPY_EVENT_TOL, maxiter: int = 100,
    ) -> float:  # fmt: skip
        """A root (s) of ``event`` on ``interp`` in ``[a, b]``.

        ``brentq`` on the scipy route; the same method and convergence test in C on the
        compiled route.
        """
        if self.loop is not None:
            return float(
                self.loop.event_root(
                    interp, event.which, event.offset, a, b, xtol=xtol, rtol=rtol,
                    maxiter=maxiter,
                )
            )  # fmt: skip
        f = functools.partial(self.event_value, interp, event)
        return float(brentq(f, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter))

    def contact_samples(
        self, sol: Any, times: Array, forces: Array
    ) -> tuple[Array, Array, Array, Array, tuple[int, Exception] | None]:
        """``(s, F_n, |F_t|, max |u|, singular)`` at ``times`` on the segment's ``sol``.

        ``singular`` is ``(index, error)`` of the first sample where the feedback fails
        (singular decoupling matrix); the scipy route evaluates no sample after it. The
        compiled route takes the rows at the mesh from the integration itself.
        """
        if self.loop is not None:
            return self.loop.contact_samples_on(sol, times, forces)
        rows: list[tuple[float, float, float, float]] = []
        singular = None
        for t, x in zip(times, sol(times).T, strict=True):
            try:
                n_, t_, u_ = self.contact(t, x, forces)
            except SynthError as error:  # the feedback's own failure at this sample
                singular = (len(rows), error)
                break
            rows.append((self.guard(x)[0], n_, t_, u_))
        s, fn, ft, torque = np.array(rows, dtype=float).reshape(-1, 4).T
        return s, fn, ft, torque, singular

    # -- contact check on one segment
    def check_contact(
        self, sol: Any, a: float, b: float, t0: float, stats: dict[str, Any], forces: Array
    ) -> None:
        o = self.o
        times = contact_sample_times(np.asarray(sol.ts, dtype=float), a, b, t0, o.sample_dt)
        s, fn, ft, torque, singular = self.contact_samples(sol, times, forces)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(fn > 0, ft / fn, np.inf)
        bad = fn < 0.0
        if o.mu is not None:
            bad |= ft > o.mu * fn
        first_bad = int(np.argmax(bad)) if bad.any() else None
        if singular is not None and (first_bad is None or singular[0] <= first_bad):
            raise singular[1]
        stats["s"].extend(zip(times.tolist(), s.tolist(), strict=False))
        if first_bad is None:
            if fn.size:
                stats["min_fn"] = min(stats["min_fn"], float(fn.min()))
                stats["max_ratio"] = max(stats["max_ratio"], float(ratio.max()))
                stats["max_torque"] = max(stats["max_torque"], float(torque.max()))
            return
        i = first_bad
        t = float(times[i])
        prev = float(times[i - 1]) if i > 0 else None
        bad_n = bool(fn[i] < 0.0)
        mu = o.mu if o.mu is not None else 0.0

        def margin(tt: float, normal: bool = bad_n, mu_: float = mu) -> float:
            n_, t_, _u = self.contact(tt, sol(tt), forces)
            return n_ if normal else mu_ * n_ - t_

        te = t
        if prev is not None and margin(prev) > 0.0 > margin(t):
            te = float(brentq(margin, prev, t, xtol=EVENT_XTOL))
        if bad_n:
            msg = (
                f"stance-foot normal force becomes negative (unilateral contact lost; "
                f"F_n = {fn[i]:.6g} N at t = {t:.9g} s)"
            )
        else:
            msg = (
                f"stance-foot friction exceeded: |F_t| > mu F_n with mu = {mu:g} "
                f"(|F_t| = {ft[i]:.6g} N, F_n = {fn[i]:.6g} N at t = {t:.9g} s)"
            )
        raise self.fail(ContactInfeasible, te, msg, sol(te))

    def contact_before_failure(
        self, t_seg: float, t_fail: float, x_seg: Array, events: tuple[Any, ...], above: bool,
        t_start: float, stats: dict[str, Any], forces: Array,
    ) -> None:  # fmt: skip
        """Raise the contact error that came before an integrator failure at ``t_fail``.

        The contact is checked on a segment's dense output once the segment is done, and
        a failed segment has none: a walker that slipped or lifted its stance foot and
        then diverged would be reported as an integrator failure (biped3d after a 75 N
        lateral push: friction exceeded 0.83 s into the step, the integrator failed at
        1.02 s). The first of ``FAILED_SEGMENT_FRACTIONS`` of ``[t_seg, t_fail]`` that
        integrates is checked; nothing is raised when none does or its contact holds.
        """
        for fraction in FAILED_SEGMENT_FRACTIONS:
            t_stop = t_seg + fraction * (t_fail - t_seg)
            if not t_stop > t_seg:
                return
            sol = self.segment(t_seg, t_stop, x_seg, events, above, forces)
            if sol.status >= 0 and sol.sol is not None:
                self.check_contact(sol.sol, t_seg, float(sol.t[-1]), t_start, stats, forces)
                return

    # -- one step
    def run(self, t_start: float, x_start: Array) -> StepRecord:
        o, guard = self.o, self.guard

        # Event functions. "above" mode (the swing foot is known to be above the ground):
        # downward crossings of s = 0 (exact, candidate impacts) and local minima of s.
        # "below" mode (after a crossing that was not an impact, or at a start on the
        # ground): only the return above s = LIFT_OFF_HEIGHT. The hysteresis keeps
        # round-off in s (e.g. s = 0 identically with the legs together) from chattering.
        ev_down = _GroundEvent(guard, 0, 0.0, -1)
        ev_min = _GroundEvent(guard, 1, 0.0, 1)
        ev_up = _GroundEvent(guard, 0, LIFT_OFF_HEIGHT, 1)

        t_end = t_start + o.max_step_time
        t_seg, x_seg = t_start, np.array(x_start, dtype=float)
        above = guard(x_seg)[0] > LIFT_OFF_HEIGHT
        pieces: list[tuple[float, float, Any]] = []
        mesh: list[float] = []
        crossings: list[float] = []
        minima: list[tuple[float, float]] = []
        stats: dict[str, Any] = {"min_fn": np.inf, "max_ratio": 0.0, "max_torque": 0.0, "s": []}

        switches = [t for t in switch_times(o.disturbances) if t_start < t < t_end]
        for _ in range(_MAX_SEGMENTS):
            events = (ev_down, ev_min) if above else (ev_up,)
            # a segment never straddles a push switch: the field is smooth inside it
            t_stop = min([t for t in switches if t > t_seg] + [t_end])
            forces = push_forces(o.disturbances, self.points, 0.5 * (t_seg + t_stop))
            sol = self.segment(t_seg, t_stop, x_seg, events, above, forces)
            t_last = float(sol.t[-1])
            if sol.status < 0:
                self.contact_before_failure(
                    t_seg, t_last, x_seg, events, above, t_start, stats, forces
                )
                raise self.fail(IntegrationFailed, t_last, f"integrator: {sol.message}", sol.y_last)
            mesh.extend(sol.t)
            if sol.status == 0 and t_stop < t_end:  # at a push switch: go on from there
                self.check_contact(sol.sol, t_seg, t_last, t_start, stats, forces)
                pieces.append((t_seg, t_last, sol.sol))
                t_seg, x_seg = t_last, np.asarray(sol.y_last, dtype=float)
                continue
            if sol.status == 0:
                self.check_contact(sol.sol, t_seg, t_last, t_start, stats, forces)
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

            s_of = functools.partial(self.event_value, interp, ev_down)
            root = _root(
                functools.partial(self.event_value, interp, ev),
                functools.partial(self.event_root, interp, ev, xtol=EVENT_XTOL, maxiter=200),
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
                    candidate = self.event_root(interp, ev_down, lo_step, root, EVENT_XTOL)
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
                    and self.event_value(interp, ev_min, t_next) <= 0.0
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
            self.check_contact(sol.sol, t_seg, end, t_start, stats, forces)  # earliest error first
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
        stats: dict[str, Any],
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
        i_n = float(impulse[self.normal_axis])
        i_t = float(np.linalg.norm(np.delete(impulse, self.normal_axis)))
        if i_n <= 0.0:
            raise self.fail(
                ContactInfeasible,
                t_imp,
                f"impact impulse normal component {i_n:.6g} N s <= 0 (the ground would pull)",
                x_minus,
            )
        if o.mu is not None and i_t > o.mu * i_n:
            raise self.fail(
                ContactInfeasible,
                t_imp,
                f"impact impulse outside the friction cone: |I_t| = {i_t:.6g} N s > "
                f"mu I_n = {o.mu:g} * {i_n:.6g} N s",
                x_minus,
            )
        T = t_imp - t_start
        lo, hi = t_start + 0.25 * T, t_start + 0.75 * T
        trajectory = DenseTrajectory(pieces, mesh)
        # The window's minimum is at a located local minimum or at an edge: both exact,
        # so the clearance does not depend on the integrator's mesh (samples only add
        # values above it).
        edges = [float(self.guard(trajectory(t))[0]) for t in (lo, hi)]
        s_mid = [s for t, s in stats["s"] if lo <= t <= hi] + [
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
            min_normal_force=float(stats["min_fn"]),
            max_friction_ratio=float(stats["max_ratio"]),
            max_torque=float(stats["max_torque"]),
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
            ``model.dynamics`` with ``control`` (a compiled closed loop is several times
            faster); it must agree with ``control``. With a vector field the state may be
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
        integrator: ``"compiled"``: each continuous phase in one C call
            (:mod:`synth.sim.stepper`: the same DOP853 with the loop's field compiled in;
            needs a ``VirtualConstraintController``, an ``Observer`` or no feedback, and no
            explicit ``control`` / ``vector_field``); ``"scipy"``: ``solve_ivp`` calling
            the field from Python (the reference route); ``"auto"``: compiled where
            possible.
        disturbances: External pushes (:class:`~synth.sim.disturbance.Disturbance`,
            absolute times) on the plant, on either route; the integration stops and
            restarts at each switch. The contact checks do not include them.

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
    if integrator not in INTEGRATORS:
        routes = ", ".join(map(repr, INTEGRATORS))
        raise InvalidInput(f"integrator must be one of {routes}, got {integrator!r}")
    if controller is not None and p is not None:
        raise InvalidInput(
            f"{model.name}: simulate(p=...) sets the unforced model's parameters; a "
            f"{type(controller).__name__} carries the plant's (build it with p=...)"
        )
    explicit = control is not None or vector_field is not None
    pushes = tuple(disturbances)
    for push in pushes:  # bad input is reported before anything runs
        check_point(model, push.point)
    points = push_points(pushes)
    if integrator == "compiled" and explicit:
        raise InvalidInput(
            f"{model.name}: the compiled integrator cannot run an explicit control or "
            f"vector_field (use integrator='scipy')"
        )
    loop = None
    first = None
    if integrator != "scipy" and not explicit:
        first = compiled_loop(model, controller, domain, p, points)
        if first is None and integrator == "compiled":
            raise InvalidInput(
                f"{model.name}: the compiled integrator runs a VirtualConstraintController, "
                f"an Observer or the unforced model, not {type(controller).__name__}"
            )
    if first is not None:
        loops: dict[str, Any] = {domain: first}  # one per domain for all steps of this call

        def loop(d: str) -> Any:
            if d not in loops:
                loops[d] = compiled_loop(model, controller, d, p, points)
            return loops[d]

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
        t_max_step=t_max_step,
        rtol=rtol,
        atol=atol,
        max_step_time=max_step_time,
        mu=mu,
        min_step_length=min_step_length,
        min_time=min_time,
        min_impact_speed=min_impact_speed,
        graze_tol=graze_tol,
        sample_dt=sample_dt,
        loop=loop,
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
            rec = simulate(
                model, controller, domain, x, steps=1, t0=t, disturbances=disturbances, **options
            ).steps[0]
            yield rec
            domain, x, t = rec.next_domain, rec.x_plus, rec.t_impact

    return walk(domain, np.asarray(x0, dtype=float), float(t0))
