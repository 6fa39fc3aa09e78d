r"""The two routes that integrate a continuous phase for :mod:`synth.sim.hybrid`.

The event loop of :func:`synth.sim.hybrid.simulate` asks five things of a route in one
domain (:class:`Route`): the guard ``(s, sigma)``, one integration segment up to its end
or the first ground event, a ground event's value and root on one integrator step's
dense output, and the contact samples (swing-foot height, stance-foot forces, torque) at
given times of a segment. Both routes run DOP853 with scipy's step-size control, so with
the same tolerances they take the same steps up to round-off:

- :class:`ScipyRoute`, the reference: ``scipy.integrate.solve_ivp`` calling the field
  of :class:`PythonLoop` from Python, ``scipy.optimize.brentq`` for the roots, the
  contact forces from the model's numpy functions;
- :class:`CompiledRoute`: the loop's field, guard and probe compiled with scipy's DOP853
  ported to C (:mod:`synth.sim.stepper`): one C call a segment, one a root, the contact
  samples probed in one batch (at the mesh, the integration's own rows).

:func:`route_choice` picks the route of a call once, from the ``integrator`` asked for
and what the controller allows; the event loop never asks which one it runs.
:class:`PythonLoop` (the closed loop evaluated from Python) also serves the event loop on
both routes where a single state is evaluated (a contact violation located between
samples). Units: s, rad, m, N, N m. Shapes: ``x`` ``(n_x,)`` (or ``(2 n_x,)`` with an
observer), ``u`` ``(n_u,)``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from modelgen.runtime import GeneratedModel
from synth.control.feedback import Controller
from synth.errors import InvalidInput, SynthError
from synth.sim.disturbance import push_acceleration
from synth.sim.stepper import EVENT, STEP_TOO_SMALL, CompiledLoop, compiled_loop

__all__ = [
    "INTEGRATORS",
    "SCIPY_EVENT_TOL",
    "ContactSamples",
    "Control",
    "GroundEvent",
    "IntegrationSettings",
    "PythonLoop",
    "Route",
    "RouteSegment",
    "ScipyRoute",
    "CompiledRoute",
    "VectorField",
    "route_choice",
]

Array = np.ndarray
#: The routes of :func:`synth.sim.hybrid.simulate` (its ``integrator``).
INTEGRATORS = ("auto", "compiled", "scipy")
#: Closed-loop input: ``control(domain, t, x) -> u`` (``(n_u,)``, N m) or ``None`` (no input).
Control = Callable[[str, float, Array], Any]
#: A compiled closed-loop field ``(domain, t, x) -> dx``, used instead of the model's
#: dynamics plus ``control`` when given (``control`` still gives the contact forces).
VectorField = Callable[[str, float, Array], Array]
#: ``(s, F_n, |F_t|, max |u|, singular)`` at the sample times, each ``(N,)`` (m, N, N,
#: N m); ``singular`` is ``(index, error)`` of the first sample where the feedback fails
#: (a singular decoupling matrix), else ``None``.
ContactSamples = tuple[Array, Array, Array, Array, tuple[int, Exception] | None]

#: solve_ivp's own event tolerance (xtol = rtol = 4 EPS), used the same way on the
#: compiled route before the refinement to ``synth.sim.hybrid.EVENT_XTOL``.
SCIPY_EVENT_TOL = 4 * float(np.finfo(float).eps)


@dataclass(frozen=True)
class IntegrationSettings:
    """DOP853's settings of every segment of a call.

    Attributes:
        rtol: Relative tolerance.
        atol: Absolute tolerance (rad, rad/s).
        max_step: Largest integrator step, s.
    """

    rtol: float
    atol: float
    max_step: float


@dataclass(frozen=True)
class GroundEvent:
    """A ground event ``guard(x)[which] - offset`` (``which`` 0: s, m; 1: sigma, m/s).

    Terminal, crossing in ``direction``: a ``solve_ivp`` event, and what the compiled
    route's C root finder needs to evaluate it itself.
    """

    guard: Callable[[Array], tuple[float, float]]
    which: int
    offset: float
    direction: int
    terminal: bool = True

    def __call__(self, t: float, x: Array) -> float:
        """The event's value at ``(t, x)`` (as ``solve_ivp`` calls it)."""
        return self.guard(x)[self.which] - self.offset


@dataclass(frozen=True)
class RouteSegment:
    """One integration segment as either route returns it (what the event loop reads).

    Attributes:
        status: 0 end reached, 1 terminal event, < 0 failure.
        message: The integrator's message on failure.
        t: Mesh ``(k,)``, s: step starts, then the time reached.
        y_last: State at ``t[-1]``.
        t_events: Per event, the root ``(1,)`` of the one that ended the segment, else
            ``(0,)``.
        sol: Callable dense output with ``ts`` (``None`` on failure).
        last: The dense output of the last step alone (``t_min``, ``t_max``).
    """

    status: int
    message: str
    t: Array
    y_last: Array
    t_events: list[Array]
    sol: Any
    last: Any


class PythonLoop:
    """The closed loop of one domain evaluated from Python: field, torques, contact forces.

    Args:
        model: The generated model.
        domain: The domain.
        control: Torques the plant receives, or ``None`` (unforced).
        vector_field: The closed-loop field, or ``None`` (``model.dynamics`` with
            ``control``).
        p: The plant's parameters (``None``: the model's).
        points: The points the push forces act on (:func:`~synth.sim.disturbance.push_points`).
    """

    def __init__(
        self,
        model: GeneratedModel,
        domain: str,
        control: Control | None,
        vector_field: VectorField | None,
        p: Any,
        points: tuple[str, ...],
    ) -> None:
        self.model, self.domain = model, domain
        self.control, self.vector_field, self.p, self.points = control, vector_field, p, points

    def u(self, t: float, x: Array) -> Any:
        """Torques ``(n_u,)`` N m at ``(t, x)``, or ``None`` without a control."""
        return None if self.control is None else self.control(self.domain, t, x)

    def rhs(self, t: float, x: Array, forces: Array) -> Array:
        """Closed-loop field plus the push ``forces`` ``(3 k,)`` N on ``points``."""
        if self.vector_field is not None:
            dx = np.array(self.vector_field(self.domain, t, x), dtype=float)
        else:
            dx = np.asarray(self.model.dynamics(self.domain, x, self.u(t, x), self.p))
        if np.any(forces):
            n = self.model.n_q
            dx = dx.copy()
            dx[n : 2 * n] += push_acceleration(self.model, self.domain, x[:n], self.points, forces)
        return dx

    def contact(self, t: float, x: Array, forces: Array) -> tuple[float, float, float]:
        """(normal force N, tangential force magnitude N) on the stance foot, max |u| N m.

        Under push ``forces`` ``(3 k,)`` N the accelerations include the pushes and the
        ground reaction (Newton's law for the whole robot) excludes their total.
        """
        model, n = self.model, self.model.n_q
        u = self.u(t, x)
        if not np.any(forces):
            F = model.grf(self.domain, x[: model.n_x], u, self.p)
        else:
            q, dq = x[:n], x[n : 2 * n]
            ddq = model.ddq(self.domain, q, dq, u, self.p)
            ddq = ddq + push_acceleration(model, self.domain, q, self.points, forces)
            p = model.default_p if self.p is None else self.p
            F = np.asarray(model.casadi[f"grf_{self.domain}"](q, dq, ddq, p)).ravel()
            F = F - forces.reshape(-1, 3).sum(axis=0)
        torque = float(np.max(np.abs(u))) if u is not None and np.size(u) else 0.0
        return float(F[2]), float(np.hypot(F[0], F[1])), torque


class Route(Protocol):
    """What the event loop asks of a route in one domain (see the module).

    Attributes:
        guard: ``x -> (s, sigma)`` (m, m/s) of the plant part of ``x``.
    """

    guard: Callable[[Array], tuple[float, float]]

    def segment(
        self,
        t0: float,
        t_end: float,
        x0: Array,
        events: tuple[GroundEvent, ...],
        above: bool,
        forces: Array,
    ) -> RouteSegment:
        """Integrate from ``(t0, x0)`` to ``t_end`` or the first of ``events``.

        ``above``: the events are the "above" ones (downward ``s``, upward ``sigma``),
        else the return above ``LIFT_OFF_HEIGHT``; ``forces``: the pushes ``(3 k,)`` N,
        constant over the segment.
        """
        ...

    def event_value(self, interp: Any, event: GroundEvent, t: float) -> float:
        """``event`` at ``t`` (s) on one integrator step's dense output ``interp``."""
        ...

    def event_root(
        self,
        interp: Any,
        event: GroundEvent,
        a: float,
        b: float,
        xtol: float,
        rtol: float = SCIPY_EVENT_TOL,
        maxiter: int = 100,
    ) -> float:
        """A root (s) of ``event`` on ``interp`` in ``[a, b]`` by Brent's method."""
        ...

    def contact_samples(self, sol: Any, times: Array, forces: Array) -> ContactSamples:
        """The contact samples at ``times`` (s) ``(N,)`` on a segment's dense output."""
        ...


class _CachedGuard:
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


class ScipyRoute:
    """The reference route: ``solve_ivp`` (DOP853) on ``loop``'s field, ``brentq``.

    Args:
        loop: The closed loop of the domain.
        settings: DOP853's settings.
    """

    def __init__(self, loop: PythonLoop, settings: IntegrationSettings) -> None:
        self.loop, self.settings = loop, settings
        self.guard: Callable[[Array], tuple[float, float]] = _CachedGuard(loop.model, loop.domain)

    def segment(
        self,
        t0: float,
        t_end: float,
        x0: Array,
        events: tuple[GroundEvent, ...],
        above: bool,
        forces: Array,
    ) -> RouteSegment:
        """:meth:`Route.segment` (``above`` is in the choice of ``events``)."""
        s = self.settings
        sol = solve_ivp(
            lambda t, x: self.loop.rhs(t, x, forces),
            (t0, t_end),
            x0,
            method="DOP853",
            dense_output=True,
            events=events,
            rtol=s.rtol,
            atol=s.atol,
            max_step=s.max_step,
        )
        last = sol.sol.interpolants[-1] if sol.sol is not None else None
        return RouteSegment(
            sol.status, str(sol.message), sol.t, sol.y[:, -1], sol.t_events, sol.sol, last
        )

    def event_value(self, interp: Any, event: GroundEvent, t: float) -> float:
        """:meth:`Route.event_value`: the guard at the interpolated state."""
        return float(event(t, interp(t)))

    def event_root(
        self, interp: Any, event: GroundEvent, a: float, b: float, xtol: float,
        rtol: float = SCIPY_EVENT_TOL, maxiter: int = 100,
    ) -> float:  # fmt: skip
        """:meth:`Route.event_root` by ``scipy.optimize.brentq``."""
        f = functools.partial(self.event_value, interp, event)
        return float(brentq(f, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter))

    def contact_samples(self, sol: Any, times: Array, forces: Array) -> ContactSamples:
        """:meth:`Route.contact_samples`, one state at a time; none after a singular one."""
        rows: list[tuple[float, float, float, float]] = []
        singular = None
        for t, x in zip(times, sol(times).T, strict=True):
            try:
                n_, t_, u_ = self.loop.contact(t, x, forces)
            except SynthError as error:  # the feedback's own failure at this sample
                singular = (len(rows), error)
                break
            rows.append((self.guard(x)[0], n_, t_, u_))
        s, fn, ft, torque = np.array(rows, dtype=float).reshape(-1, 4).T
        return s, fn, ft, torque, singular


class CompiledRoute:
    """The compiled route: the segment, event roots and contact samples in C.

    Args:
        compiled: The domain's compiled stepper (:func:`~synth.sim.stepper.compiled_loop`).
        settings: DOP853's settings.
    """

    def __init__(self, compiled: CompiledLoop, settings: IntegrationSettings) -> None:
        self.compiled, self.settings = compiled, settings
        self.guard: Callable[[Array], tuple[float, float]] = compiled.guard

    def segment(
        self,
        t0: float,
        t_end: float,
        x0: Array,
        events: tuple[GroundEvent, ...],
        above: bool,
        forces: Array,
    ) -> RouteSegment:
        """:meth:`Route.segment`: one C call; the ending event's root as solve_ivp's."""
        s = self.settings
        mode, lift = (0, 0.0) if above else (1, events[0].offset)  # 1: s - lift, upward
        seg = self.compiled.integrate(
            t0, x0, t_end, rtol=s.rtol, atol=s.atol, max_step=s.max_step, mode=mode,
            lift=lift, forces=forces,
        )  # fmt: skip
        if seg.status < 0 or seg.steps is None:
            message = (
                "Required step size is less than spacing between numbers."
                if seg.status == STEP_TOO_SMALL
                else "closed-loop field evaluation failed (non-finite value)"
            )
            return RouteSegment(-1, message, np.array([seg.t]), seg.y, [], None, None)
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
        return RouteSegment(status, "", steps.ts, y_last, t_events, steps, steps.last_step())

    def event_value(self, interp: Any, event: GroundEvent, t: float) -> float:
        """:meth:`Route.event_value`, in C."""
        return float(self.compiled.event_value(interp, event.which, event.offset, t))

    def event_root(
        self, interp: Any, event: GroundEvent, a: float, b: float, xtol: float,
        rtol: float = SCIPY_EVENT_TOL, maxiter: int = 100,
    ) -> float:  # fmt: skip
        """:meth:`Route.event_root`: brentq's method and convergence test, in C."""
        return float(
            self.compiled.event_root(
                interp, event.which, event.offset, a, b, xtol=xtol, rtol=rtol, maxiter=maxiter
            )
        )

    def contact_samples(self, sol: Any, times: Array, forces: Array) -> ContactSamples:
        """:meth:`Route.contact_samples`: the integration's own rows at the mesh."""
        return self.compiled.contact_samples_on(sol, times, forces)


def route_choice(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    integrator: str,
    *,
    explicit: bool,
    p: Any,
    push_points: tuple[str, ...],
    settings: IntegrationSettings,
) -> Callable[[PythonLoop], Route]:
    """The route of each domain for one simulation: ``route(loop) -> Route``.

    ``"scipy"``, or an explicit ``control`` / ``vector_field`` (``explicit``): the scipy
    route. ``"compiled"``: the compiled route, which runs a
    ``VirtualConstraintController``, an ``Observer`` or the unforced model (parameters
    ``p``) and nothing explicit. ``"auto"``: compiled where possible. A compiled loop is
    built once a domain for all steps of the call; ``domain`` is the first step's.

    Raises:
        InvalidInput: An unknown ``integrator``, or ``"compiled"`` where it cannot run.
    """
    if integrator not in INTEGRATORS:
        routes = ", ".join(map(repr, INTEGRATORS))
        raise InvalidInput(f"integrator must be one of {routes}, got {integrator!r}")
    if integrator == "compiled" and explicit:
        raise InvalidInput(
            f"{model.name}: the compiled integrator cannot run an explicit control or "
            f"vector_field (use integrator='scipy')"
        )

    def scipy_route(loop: PythonLoop) -> Route:
        return ScipyRoute(loop, settings)

    if integrator == "scipy" or explicit:
        return scipy_route
    first = compiled_loop(model, controller, domain, p, push_points)
    if first is None:
        if integrator == "compiled":
            raise InvalidInput(
                f"{model.name}: the compiled integrator runs a VirtualConstraintController, "
                f"an Observer or the unforced model, not {type(controller).__name__}"
            )
        return scipy_route
    loops: dict[str, CompiledLoop | None] = {domain: first}

    def compiled_route(loop: PythonLoop) -> Route:
        if loop.domain not in loops:
            loops[loop.domain] = compiled_loop(model, controller, loop.domain, p, push_points)
        compiled = loops[loop.domain]
        return scipy_route(loop) if compiled is None else CompiledRoute(compiled, settings)

    return compiled_route
