"""The compiled continuous phase: scipy's DOP853 and the closed-loop field in one C library.

``solve_ivp`` calls the compiled field from Python at every stage, each call with its
own overhead. Here one C call integrates a whole segment: the loop of
:mod:`synth.sim.loops` (phase, field, guard, probe) and ``templates/c/hybrid_stepper.c.jinja``
(a port of scipy's DOP853: tableau, error norm, step-size control, initial step and
dense output, with the ground events of :mod:`synth.sim.hybrid` tested at every accepted
step) are generated into one C file and compiled through
:func:`modelgen.compiler.cached_library` (content-hashed, beside the model). The C code
holds no global state and ctypes releases the GIL during a call, so threads can run
segments in parallel (:func:`synth.sim.batch.simulate_batch`).

:meth:`CompiledLoop.integrate` returns the accepted steps as a :class:`DenseSteps`,
scipy's ``Dop853DenseOutput`` evaluated over many steps at once, each step's
coefficients computed in C when the step is first evaluated inside, with the loop's
probe rows at the mesh (the field at a step's end is evaluated with the probe, for
:meth:`CompiledLoop.contact_samples_on`); :mod:`synth.sim.hybrid` (through
:class:`synth.sim.routes.CompiledRoute`) then locates the event roots on them as on the
scipy route, by Brent's method with brentq's convergence test, but in C
(:meth:`CompiledLoop.event_root`: one call a root). The scipy route stays the reference:
``tests/test_stepper.py`` compares the two.
"""

from __future__ import annotations

import bisect
import collections
import ctypes
import functools
import hashlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy

# scipy's own DOP853 tableau (a private module, read at generation time only: the cache
# key holds scipy's version, so another release regenerates the library)
from scipy.integrate._ivp import dop853_coefficients as dop853

from modelgen.compiler import LibrarySource, cached_libraries, casadi_source, ctypes_library
from modelgen.emit import render_template
from modelgen.runtime import GeneratedModel
from synth.control.feedback import Controller
from synth.control.virtual_constraints import DECOUPLING_RCOND
from synth.sim import loops
from synth.sim.loops import LoopDefinition

__all__ = [
    "CAPACITY",
    "FINISHED",
    "EVENT",
    "STEP_TOO_SMALL",
    "EVAL_FAILED",
    "DenseSteps",
    "Segment",
    "CompiledLoop",
    "compiled_loop",
    "loop_library",
    "loop_libraries",
    "loop_source",
]

TEMPLATE = "c/hybrid_stepper.c.jinja"
#: Status codes of ``hz_integrate`` (see the template).
FINISHED, EVENT, BUFFER_FULL, STEP_TOO_SMALL, EVAL_FAILED = 0, 1, 2, -1, -2
#: Steps stored per C call; a longer segment continues in further calls.
CAPACITY = 512
_POWER = dop853.INTERPOLATOR_POWER
#: Stages stored per accepted step (K_0 .. K_12; the template's HZ_KEPT).
_KEPT_STAGES = dop853.N_STAGES + 1

Array = np.ndarray
_DOUBLES = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
_COMPILE_LOCK = threading.Lock()
_DP, _IP, _LP = (ctypes.POINTER(t) for t in (ctypes.c_double, ctypes.c_int, ctypes.c_long))
_C = ctypes.c_double
#: The C entry points of the stepper library (see the template).
_SIGNATURES: dict[str, tuple[Any, list[Any]]] = {
    "hz_integrate": (ctypes.c_int, [
        _DP, _DOUBLES, _DP, _C, _DOUBLES, _C, _C, _C, ctypes.c_int, _C, ctypes.c_int,
        _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES, _DOUBLES, _IP, _IP, _LP,
    ]),
    "hz_probe": (ctypes.c_int, [ctypes.c_int, _DOUBLES, _DOUBLES, _DOUBLES, ctypes.c_void_p]),
    # raw addresses: ndpointer's checks cost more than the guard or a step's dense output
    # (the Python side checks shape and dtype)
    "hz_dense": (ctypes.c_int, [ctypes.c_int, *[ctypes.c_void_p] * 6]),
    "hz_guard_at": (ctypes.c_int, [ctypes.c_void_p, ctypes.c_void_p]),
    # one step's start state and coefficients by address (DenseSteps' arrays), its span,
    # which guard output, offset, then (t, g*) or (a, b, xtol, rtol, maxiter, root*)
    "hz_event_at": (ctypes.c_int, [
        ctypes.c_void_p, ctypes.c_void_p, _C, _C, ctypes.c_int, _C, _C, _DP,
    ]),
    "hz_event_root": (ctypes.c_int, [
        ctypes.c_void_p, ctypes.c_void_p, _C, _C, ctypes.c_int, _C, _C, _C, _C, _C,
        ctypes.c_int, _DP,
    ]),
    "hz_series_at": (ctypes.c_int, [_DOUBLES, _C, _DOUBLES]),
    "hz_state_size": (ctypes.c_int, []),
    "hz_probe_size": (ctypes.c_int, []),
}  # fmt: skip


class DenseSteps:
    """Dense output of consecutive DOP853 steps (scipy's ``Dop853DenseOutput``, batched).

    A step's coefficients cost three field evaluations, so they are computed when the
    step is first evaluated inside (:meth:`coefficients`): the contact samples, a trace
    and the event roots need few of a segment's steps. At a step's ends no coefficients
    are needed: the value there is the stored state (at the end, ``y_old + F[0]`` with
    ``F[0] = y_new - y_old``, which is what the polynomial gives).

    Args:
        starts: Step start times ``(k,)``, s; ``ends`` ``(k,)`` their ends.
        y_old: States at the step starts ``(k, n)``.
        stages: The steps' stages ``(k, 13, n)`` (DOP853's K_0 .. K_12).
        y_end: State at ``ends[-1]`` ``(n,)``.
        ts: The solution's mesh as ``solve_ivp`` reports it: step starts, then the last
            time reached (an event root or the segment's end); an evaluation at a mesh
            time uses the step to its left, as ``OdeSolution`` does.
        dense: ``(starts, ends, y_old, stages) -> F`` ``(m, 7, n)`` (scipy's ``F``) of
            ``m`` of these steps (:meth:`CompiledLoop.integrate` binds the segment's P).
        probes: The loop's probe rows ``(k + 1, n_probe)`` at the integrator's states at
            ``starts`` and ``ends[-1]`` (evaluated with the field there), and ``rcond``
            ``(k + 1,)`` their decoupling matrices' (0 without one).
        cache: Coefficient array ``(k, 7, n)`` and its ``(k,)`` flags of computed steps to
            share (:meth:`last_step`); default new ones.
    """

    def __init__(
        self,
        starts: Array,
        ends: Array,
        y_old: Array,
        stages: Array,
        y_end: Array,
        ts: Array,
        dense: Callable[[Array, Array, Array, Array], Array],
        probes: Array,
        rcond: Array,
        cache: tuple[Array, Array] | None = None,
    ) -> None:
        self.starts, self.ends, self.y_old, self.stages = starts, ends, y_old, stages
        self.probes, self.rcond = probes, rcond
        self.y_end = y_end
        self.ts = ts
        self.t_min = float(starts[0])
        self.t_max = float(ends[-1])
        self._dense = dense
        k, n = y_old.shape
        F, ready = cache or (np.empty((k, _POWER, n)), np.zeros(k, dtype=bool))
        self._F: Array = F
        self._ready: Array = ready

    def last_step(self) -> DenseSteps:
        """The last step alone (its full span ``[t_min, t_max]``), sharing the cache."""
        k = len(self.starts) - 1
        return DenseSteps(
            self.starts[k:], self.ends[k:], self.y_old[k:], self.stages[k:], self.y_end,
            self.ts[-2:], self._dense, self.probes[k:], self.rcond[k:],
            (self._F[k:], self._ready[k:]),
        )  # fmt: skip

    def probe_rows(self, times: Array) -> Array:
        """Rows of :attr:`probes` at ``times`` (s) ``(N,)``.

        -1 where a time is not a step start or the end of the last step (``ts[-1]``
        when no event root moved it).
        """
        k = len(self.starts)
        j = np.minimum(np.searchsorted(self.starts, times), k - 1)
        rows = np.where(self.starts[j] == times, j, -1)
        if self.ts[-1] == self.t_max:
            rows[times == self.t_max] = k
        return rows

    def coefficients(self, index: Array | None = None) -> Array:
        """Dense-output coefficients ``(m, 7, n)`` of the steps ``index`` (default all).

        Computed once a step, on first use; with ``index`` ``None`` the cache itself.
        """
        wanted = slice(None) if index is None else np.asarray(index)
        ready = self._ready[wanted]
        if not ready.all():  # (the event roots and repeated samples find them ready)
            missing = np.unique(np.arange(len(self.starts))[wanted][~ready])
            self._F[missing] = self._dense(
                self.starts[missing], self.ends[missing], self.y_old[missing],
                self.stages[missing],
            )  # fmt: skip
            self._ready[missing] = True
        return self._F if index is None else self._F[wanted]

    def _end_state(self, k: Array) -> Array:
        """States at the ends of the steps ``k`` (the next step's start, or ``y_end``)."""
        nxt = np.asarray(k) + 1
        last = nxt == len(self.starts)
        out = self.y_old[np.where(last, 0, nxt)]
        out[last] = self.y_end
        return out

    def __call__(self, t: Any) -> Array:
        """State at ``t`` (s): ``(n,)`` for a scalar, ``(n, len(t))`` for an array."""
        ts = np.asarray(t, dtype=float)
        if ts.ndim == 0:  # the event root finders' case: scalar weights, one product
            k = bisect.bisect_left(self.ts, float(ts)) - 1
            k = min(max(k, 0), len(self.starts) - 1)
            x = (float(ts) - self.starts[k]) / (self.ends[k] - self.starts[k])
            if x == 0.0:
                return self.y_old[k].copy()
            if x == 1.0:
                return (self._end_state(np.array([k]))[0] - self.y_old[k]) + self.y_old[k]
            # the Horner scheme below, expanded: F[m] carries the product of its factors
            weights = np.empty(_POWER)
            factor = 1.0
            for j in range(_POWER - 1, -1, -1):
                factor *= x if j % 2 == 0 else 1.0 - x
                weights[_POWER - 1 - j] = factor
            return weights @ self.coefficients(np.array([k]))[0] + self.y_old[k]
        tt = np.atleast_1d(ts)
        i = np.searchsorted(self.ts, tt, side="left") - 1
        i = np.clip(i, 0, len(self.starts) - 1)
        t_old = self.starts[i]
        x = (tt - t_old) / (self.ends[i] - t_old)
        y = self.y_old[i]  # a copy; x = 0 stays there
        end = x == 1.0
        if end.any():
            y[end] += self._end_state(i[end]) - self.y_old[i[end]]
        inside = ~end & (x != 0.0)
        if inside.any():
            F = self.coefficients(i[inside])
            xs = x[inside, None]
            acc = np.zeros((F.shape[0], self.y_old.shape[1]))
            for j in range(_POWER):  # Horner in x and 1 - x, highest term first
                acc += F[:, _POWER - 1 - j]
                acc *= xs if j % 2 == 0 else 1.0 - xs
            y[inside] = acc + self.y_old[i[inside]]
        return y.T


@dataclass(frozen=True)
class Segment:
    """What one :meth:`CompiledLoop.integrate` call produced.

    Attributes:
        status: ``FINISHED``, ``EVENT``, ``STEP_TOO_SMALL`` or ``EVAL_FAILED``.
        active: Indices of the events that changed sign in the last step (``EVENT``).
        steps: The accepted steps (``None`` if none was taken).
        t: Time reached (end of the last step), s.
        y: State there ``(n,)``.
        evaluations: Field evaluations in this call (the dense output's, made later and
            only for the steps evaluated inside, not included).
    """

    status: int
    active: tuple[int, ...]
    steps: DenseSteps | None
    t: float
    y: Array
    evaluations: int


class CompiledLoop:
    """The compiled stepper of one loop (domain, controller structure) and its parameters.

    Args:
        library: The compiled library.
        definition: The loop it was generated from.
    """

    def __init__(self, library: Path, definition: LoopDefinition) -> None:
        lib = ctypes_library(library, _SIGNATURES)
        self._lib = lib
        self.n = int(lib.hz_state_size())
        self.n_probe = int(lib.hz_probe_size())
        self.definition = definition
        self.n_forces = 3 * len(definition.push_points)
        self.P = np.ascontiguousarray(
            np.concatenate([definition.parameters, np.zeros(self.n_forces)]), dtype=float
        )

    def _with_forces(self, forces: Array | None) -> Array:
        """The packed ``P`` with the push ``forces`` ``(3 k,)`` N in its last entries."""
        if forces is None or not self.n_forces:
            return self.P
        P = self.P.copy()
        P[P.size - self.n_forces :] = forces
        return P

    def integrate(
        self,
        t0: float,
        y0: Array,
        t_end: float,
        *,
        rtol: float,
        atol: float,
        max_step: float,
        mode: int,
        lift: float,
        forces: Array | None = None,
    ) -> Segment:
        """Integrate from ``(t0, y0)`` to ``t_end`` or the first ground event.

        Args:
            t0: Start time, s.
            y0: Start state ``(n,)``.
            t_end: End of the span, s.
            rtol: Relative tolerance of DOP853.
            atol: Absolute tolerance of DOP853.
            max_step: Largest step, s.
            mode: 0: events ``s`` (downward) and ``sigma`` (upward); 1: ``s - lift``
                (upward), as the "above" and "below" modes of :mod:`synth.sim.hybrid`.
            lift: ``LIFT_OFF_HEIGHT``, m.
            forces: Push forces ``(3 k,)`` N on the definition's push points, constant
                over the segment (default none).
        """
        P = self._with_forces(forces)
        t = ctypes.c_double(t0)
        h_abs = ctypes.c_double(0.0)  # <= 0: scipy's initial step selection
        y = np.array(y0, dtype=float)
        n_steps, active, nfev = ctypes.c_int(0), ctypes.c_int(0), ctypes.c_long(0)
        bounds, starts, stages, probes, rconds = [], [], [], [], []
        evaluations = 0
        while True:
            ts = np.empty(CAPACITY + 1)
            Y0 = np.empty((CAPACITY, self.n))
            K = np.empty((CAPACITY, _KEPT_STAGES, self.n))
            R = np.empty((CAPACITY + 1, self.n_probe))
            RC = np.empty(CAPACITY + 1)
            status = self._lib.hz_integrate(
                ctypes.byref(t), y, ctypes.byref(h_abs), t_end, P,
                rtol, atol, max_step, mode, lift,
                CAPACITY, ts, Y0, K, R, RC, ctypes.byref(n_steps), ctypes.byref(active),
                ctypes.byref(nfev),
            )  # fmt: skip
            k = n_steps.value
            evaluations += nfev.value
            if k:
                bounds.append(ts[: k + 1])
                starts.append(Y0[:k])
                stages.append(K[:k])
                probes.append(R[: k + 1])
                rconds.append(RC[: k + 1])
            if status != BUFFER_FULL:
                break
        steps = None
        if bounds:
            # each call's rows start where the previous call's ended: keep that one once
            def joined(parts: list[Array]) -> Array:
                return np.concatenate([b[:-1] for b in parts] + [parts[-1][-1:]])

            edges = joined(bounds)
            steps = DenseSteps(
                edges[:-1],
                edges[1:],
                np.concatenate(starts),
                np.concatenate(stages),
                y.copy(),
                edges.copy(),
                functools.partial(self._dense_coefficients, P),
                joined(probes),
                joined(rconds),
            )
        hit = tuple(i for i in range(2) if active.value >> i & 1)
        return Segment(status, hit, steps, float(t.value), y, evaluations)

    def contact_samples(
        self, Z: Array, forces: Array | None = None
    ) -> tuple[Array, Array, Array, Array, tuple[int, Exception] | None]:
        """Swing-foot height (m), stance-foot forces (N) and torque at ``Z`` ``(N, n)``.

        ``forces`` are the push forces acting at those states (as in :meth:`integrate`).

        Returns:
            ``(s, F_n, |F_t|, max |u|, singular)``, each ``(N,)`` (``max |u|`` in N m, 0
            for the unforced model); ``singular`` is ``(index, error)`` of the first state
            with a singular decoupling matrix, else ``None``.
        """
        rcond = np.empty(len(Z))
        out = self.probe(Z, forces, rcond if self.definition.n_torque else None)
        return self._contact_fields(out, rcond, lambda i: Z[i])

    def contact_samples_on(
        self, steps: DenseSteps, times: Array, forces: Array | None = None
    ) -> tuple[Array, Array, Array, Array, tuple[int, Exception] | None]:
        """:meth:`contact_samples` at ``times`` (s) ``(N,)`` on a segment's ``steps``.

        At the mesh the rows are the integration's own (:attr:`DenseSteps.probes`, at
        the integrator's states); the other times are probed at the dense output.
        ``forces``: the segment's push forces.
        """
        times = np.asarray(times, dtype=float)
        rows = steps.probe_rows(times)
        out = np.empty((times.size, self.n_probe))
        rcond = np.empty(times.size)
        known = rows >= 0
        out[known] = steps.probes[rows[known]]
        rcond[known] = steps.rcond[rows[known]]
        other = np.flatnonzero(~known)
        if other.size:
            measured = np.empty(other.size)
            out[other] = self.probe(
                steps(times[other]).T, forces, measured if self.definition.n_torque else None
            )
            rcond[other] = measured
        return self._contact_fields(out, rcond, lambda i: steps(times[i]))

    def _contact_fields(
        self, out: Array, rcond: Array, state: Callable[[int], Array]
    ) -> tuple[Array, Array, Array, Array, tuple[int, Exception] | None]:
        """The contact checks' fields of probe rows ``out`` with their ``rcond``.

        ``state(i)``: the state of row ``i`` (for the error of a singular matrix).
        """
        m = self.definition.n_torque
        singular = None
        first = len(loops.PROBE_FIELDS)
        torque = np.zeros(len(out))
        if m:
            torque = np.abs(out[:, first : first + m]).max(axis=1)
            bad = np.flatnonzero(~(rcond > DECOUPLING_RCOND))
            if bad.size:
                i = int(bad[0])
                singular = (i, self.definition.singular_error(state(i), float(rcond[i])))
        return out[:, 0], out[:, 2], out[:, 3], torque, singular

    def phase_curve(self, tau: float) -> Array:
        """The outputs' phase curve ``(H q*, H q*', H q*'')`` ``(3, n_u)`` at ``tau`` (rad).

        As the C code evaluates it for the field and the probe (q*' in tau).
        """
        series = self.definition.series
        if series is None:
            raise ValueError(f"{self.definition.name} has no phase curve")
        out = np.empty(3 * series.rows)
        if self._lib.hz_series_at(self.P, float(tau), out) != 0:
            raise FloatingPointError("phase curve evaluation failed")
        return out.reshape(3, series.rows)

    def guard(self, z: Array) -> tuple[float, float]:
        """Swing-foot height (m) and its rate (m/s) at the loop state ``z`` ``(n,)``.

        The loop's own compiled guard (``model.guard`` of the plant part, without the
        Python call layer). The event root finders evaluate it in C instead
        (:meth:`event_value`, :meth:`event_root`).
        """
        z = np.ascontiguousarray(z, dtype=float)
        if z.shape != (self.n,):
            raise ValueError(
                f"{self.definition.name}: guard needs a state ({self.n},), got {z.shape}"
            )
        out = np.empty(2)
        if self._lib.hz_guard_at(z.ctypes.data, out.ctypes.data) != 0:
            raise FloatingPointError("guard evaluation failed")
        return float(out[0]), float(out[1])

    def _dense_coefficients(
        self, P: Array, starts: Array, ends: Array, y_old: Array, stages: Array
    ) -> Array:
        """``F`` ``(m, 7, n)`` of ``m`` steps of a segment integrated under ``P`` (C)."""
        m = len(starts)
        F = np.empty((m, _POWER, self.n))
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (starts, ends, y_old, stages)]
        shapes = [(m,), (m,), (m, self.n), (m, _KEPT_STAGES, self.n)]
        if [a.shape for a in arrays] != shapes or not P.flags.c_contiguous:
            raise ValueError(f"{self.definition.name}: dense output of steps of another shape")
        addresses = [a.ctypes.data for a in (*arrays, P, F)]
        if self._lib.hz_dense(m, *addresses) != 0:
            raise FloatingPointError("dense output: field evaluation failed")
        return F

    def _one_step(self, steps: DenseSteps) -> tuple[int, int, float, float]:
        """Addresses of the start state and coefficients of ``steps``' only step, its span.

        The coefficients are ``steps``' own cache, which lives as long as ``steps``.
        """
        F = steps.coefficients()
        if len(steps.starts) != 1 or F.shape[1:] != (_POWER, self.n):
            raise ValueError(f"{self.definition.name}: event roots need one step of this loop")
        if not (F.flags.c_contiguous and steps.y_old.flags.c_contiguous):
            raise ValueError(f"{self.definition.name}: the step's arrays must be contiguous")
        return steps.y_old.ctypes.data, F.ctypes.data, steps.t_min, steps.t_max

    def event_value(self, steps: DenseSteps, which: int, offset: float, t: float) -> float:
        """``guard(steps(t))[which] - offset`` on one step (``which`` 0: s, m; 1: sigma, m/s).

        ``steps``: one step (:meth:`DenseSteps.last_step`); ``t`` (s) inside it.
        """
        g = ctypes.c_double(0.0)
        if self._lib.hz_event_at(*self._one_step(steps), which, offset, t, ctypes.byref(g)):
            raise FloatingPointError("guard evaluation failed")
        return g.value

    def event_root(
        self,
        steps: DenseSteps,
        which: int,
        offset: float,
        a: float,
        b: float,
        *,
        xtol: float,
        rtol: float,
        maxiter: int,
    ) -> float:
        """A root (s) in ``[a, b]`` of :meth:`event_value` by Brent's method, in C.

        The same convergence test as ``scipy.optimize.brentq`` (half the bracket below
        ``(xtol + rtol |t|) / 2``), and its errors.

        Raises:
            ValueError: ``f(a)`` and ``f(b)`` have one sign.
            RuntimeError: No convergence in ``maxiter`` iterations.
            FloatingPointError: The guard failed.
        """
        root = ctypes.c_double(0.0)
        status = self._lib.hz_event_root(
            *self._one_step(steps), which, offset, a, b, xtol, rtol, maxiter, ctypes.byref(root)
        )
        if status == 1:
            raise ValueError("f(a) and f(b) must have different signs")
        if status == 2:
            raise RuntimeError(f"event root: no convergence in {maxiter} iterations")
        if status != 0:
            raise FloatingPointError("guard evaluation failed")
        return root.value

    def probe(self, Z: Array, forces: Array | None = None, rcond: Array | None = None) -> Array:
        """Probe outputs ``(N, n_probe)`` at states ``Z`` ``(N, n)`` (see synth.sim.loops).

        With ``rcond`` ``(N,)`` (a loop with a decoupling matrix), the matrices' exact
        1-norm reciprocal condition numbers are written there (C's ``hz_rcond``: from the
        inverse by LU with partial pivoting; 0 if singular or not finite).
        """
        Z = np.ascontiguousarray(Z, dtype=float)
        out = np.empty((Z.shape[0], self.n_probe))
        if rcond is not None and not (
            self.definition.n_torque
            and rcond.shape == (Z.shape[0],)
            and rcond.dtype == np.float64
            and rcond.flags.c_contiguous
            and rcond.flags.writeable
        ):
            raise ValueError(
                f"{self.definition.name}: rcond must be a writable float array "
                f"({Z.shape[0]},), for a loop with a decoupling matrix"
            )
        if Z.shape[0]:
            target = None if rcond is None else rcond.ctypes.data
            if self._lib.hz_probe(Z.shape[0], Z, self._with_forces(forces), out, target) != 0:
                raise FloatingPointError("probe evaluation failed")
        return out


@functools.lru_cache(maxsize=1)
def _source_key() -> str:
    """Text of everything the generated C depends on besides the model and the loop key."""
    from importlib import metadata, resources

    import synth.sim.disturbance as disturbance
    from synth.control.compiled import EXPRESSION_SOURCES

    parts = [
        resources.files("templates").joinpath(TEMPLATE).read_text(),
        *(path.read_text() for path in EXPRESSION_SOURCES),
        *(Path(str(m.__file__)).read_text() for m in (loops, disturbance)),
        Path(__file__).read_text(),
        scipy.__version__,  # the tableau is scipy's
        metadata.version("casadi"),  # CasADi's code generation
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def loop_source(model: GeneratedModel, definition: LoopDefinition) -> str:
    """The C text of ``definition``'s stepper library (what :func:`loop_libraries` compiles)."""
    field, guard, probe, phase = definition.build()
    functions = tuple(f for f in (field, guard, probe, phase) if f is not None)
    sizes = {
        k: max(1, *(int(getattr(f, k)()) for f in functions))
        for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")
    }

    def numbers(a: Any) -> list[str]:
        return [repr(float(v)) for v in np.ravel(a)]

    return render_template(
        TEMPLATE,
        stamp=(
            f"Generated by synth.sim.stepper from templates/{TEMPLATE} for model "
            f"{model.name} (sha256:{model.meta['hash']}), loop {definition.name}; do not edit"
        ),
        scipy_version=scipy.__version__,
        casadi_code=casadi_source(list(functions)),
        n=definition.n_state,
        n_probe=int(probe.size1_out(1)),
        # the decoupling matrix follows the fields and the torques (synth.sim.loops)
        n_decoupling=definition.n_torque,
        decoupling_offset=len(loops.PROBE_FIELDS) + definition.n_torque,
        A=[numbers(row) for row in dop853.A],
        B=numbers(dop853.B),
        C=numbers(dop853.C),
        E3=numbers(dop853.E3),
        E5=numbers(dop853.E5),
        D=[numbers(row) for row in dop853.D],
        field=field.name(),
        guard=guard.name(),
        probe=probe.name(),
        phase=phase.name() if phase is not None else None,
        series=definition.series,
        series_header=loops.SERIES_HEADER,
        **sizes,
    )


def compiled_loop(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    p: Any = None,
    push_points: tuple[str, ...] = (),
) -> CompiledLoop | None:
    """The compiled stepper of ``controller`` in ``domain``.

    ``controller``: a virtual-constraint controller, an observer, or ``None`` for the
    unforced model with parameters ``p`` (a controller's loop carries the controller's
    own); ``push_points``: the points external forces push (a separate library). ``None``
    if the controller has no loop definition (:func:`synth.sim.loops.loop_definition`).
    The library is compiled on first use (the other domains' libraries compile beside
    it, one compiler per core, since a walk needs them all) and cached by content hash
    in the package's build folder (:func:`modelgen.locations.build_dir`); loaded
    libraries are shared by the threads of a process.
    The loops of the last LOOP_CACHE (controller, domain) pairs are kept: a walk asks for
    its loop at every step, and a controller's parameters never change (its parameter
    arguments are cached the same way), so the loop is packed and loaded once. The
    cache holds the controllers (by identity), so it is bounded.
    """
    if controller is None:  # the unforced model: keyed by p, rarely walked
        return _new_compiled_loop(model, controller, domain, p, push_points)
    key = (id(model), id(controller), domain, tuple(push_points))
    with _LOOPS_LOCK:
        if key in _LOOPS:
            _LOOPS.move_to_end(key)
            return _LOOPS[key][2]
    loop = _new_compiled_loop(model, controller, domain, p, push_points)
    with _LOOPS_LOCK:
        _LOOPS[key] = (model, controller, loop)  # holding both keeps their ids unique
        while len(_LOOPS) > LOOP_CACHE:
            _LOOPS.popitem(last=False)
    return loop


#: Loops kept by :func:`compiled_loop` (most recently used).
LOOP_CACHE = 32
_LOOPS: collections.OrderedDict[tuple[int, int, str, tuple[str, ...]], Any] = (
    collections.OrderedDict()
)
_LOOPS_LOCK = threading.Lock()


def _new_compiled_loop(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    p: Any,
    push_points: tuple[str, ...],
) -> CompiledLoop | None:
    """:func:`compiled_loop` without the cache of controllers' loops."""
    definition = loops.loop_definition(model, controller, domain, p, push_points)
    if definition is None:
        return None
    others = [
        loops.loop_definition(model, controller, d, p, push_points)
        for d in loops.loop_domains(model, controller)
        if d != domain
    ]
    libraries = loop_libraries(model, [definition, *(d for d in others if d is not None)])
    return CompiledLoop(libraries[0], definition)


def loop_libraries(
    model: GeneratedModel, definitions: list[LoopDefinition], directory: Path | None = None
) -> list[Path]:
    """The compiled libraries of ``definitions``, the missing ones generated and compiled.

    They live in the build folder (:func:`modelgen.locations.build_dir`) of ``directory``
    (default: the model's package) by content hash;
    the missing ones compile at once (:func:`modelgen.compiler.cached_libraries`).
    """
    source_key = _source_key()

    def generate(definition: LoopDefinition) -> Callable[[], str]:
        return lambda: loop_source(model, definition)

    sources = [
        LibrarySource(
            directory or model.package_dir,
            d.name,
            generate(d),
            model.meta["hash"] + source_key + d.name + d.key,
        )
        for d in definitions
    ]
    with _COMPILE_LOCK:  # threads asking for the same library wait for one compile
        return cached_libraries(sources)


def loop_library(
    model: GeneratedModel, definition: LoopDefinition, directory: Path | None = None
) -> Path:
    """The compiled library of ``definition`` (:func:`loop_libraries` of one)."""
    return loop_libraries(model, [definition], directory)[0]
