"""What a hybrid simulation returns: one record per step and the run of steps.

A run of :func:`synth.sim.hybrid.simulate` is a :class:`Simulation`: the steps in order
and where the last impact left the state. Each :class:`StepRecord` is one continuous
phase ended by its impact (pre- and post-impact states, the impulse, the contact and
clearance statistics the simulator sampled) and carries the phase's dense state
trajectory, a :class:`DenseTrajectory` pieced from the integrator's dense outputs, so
that any time inside the step can be evaluated after the run. The event semantics that
produce these values (what counts as an impact, ground crossings, tolerances) are
stated in :mod:`synth.sim.hybrid`. Units: s, rad, m, N, N s.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["DenseTrajectory", "Simulation", "StepRecord"]

Array = np.ndarray


class DenseTrajectory:
    """Continuous state trajectory of one step, pieced from ``solve_ivp`` dense outputs.

    Args:
        pieces: ``(t_a, t_b, sol)`` with ``sol`` callable on ``[t_a, t_b]`` (a
            ``scipy.integrate.OdeSolution``), contiguous and increasing in time.
        mesh: The integrator's accepted step times, s.
    """

    def __init__(self, pieces: Sequence[tuple[float, float, Any]], mesh: Sequence[float]) -> None:
        if not pieces:
            raise ValueError("DenseTrajectory needs at least one piece")
        self._starts = [float(a) for a, _, _ in pieces]
        self._pieces = list(pieces)
        self.t_min: float = float(pieces[0][0])
        self.t_max: float = float(pieces[-1][1])
        self.mesh: Array = np.unique(np.asarray(mesh, dtype=float))

    def _piece(self, t: float) -> Any:
        i = bisect.bisect_right(self._starts, t) - 1
        return self._pieces[min(max(i, 0), len(self._pieces) - 1)][2]

    def __call__(self, t: Any) -> Array:
        """State at time(s) ``t`` (s): ``(n_x,)`` for a scalar, ``(n_x, len(t))`` for an array."""
        ts = np.asarray(t, dtype=float)
        span = max(1.0, abs(self.t_max)) * 1e-12
        if ts.size and (ts.min() < self.t_min - span or ts.max() > self.t_max + span):
            raise ValueError(
                f"t outside the trajectory [{self.t_min:.9g}, {self.t_max:.9g}] s: "
                f"[{ts.min():.9g}, {ts.max():.9g}]"
            )
        if ts.ndim == 0:
            return np.asarray(self._piece(float(ts))(float(ts)), dtype=float)
        which = np.clip(np.searchsorted(self._starts, ts, side="right") - 1, 0, None)
        out: Array | None = None
        for i in np.unique(which):
            sel = which == i
            vals = np.asarray(self._pieces[i][2](ts[sel]), dtype=float)
            if out is None:
                out = np.empty((vals.shape[0], ts.size))
            out[:, sel] = vals
        if out is None:  # no times
            out = np.empty((np.asarray(self._pieces[0][2](self.t_min)).size, 0))
        return out


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One continuous phase of a domain ended by its impact.

    Attributes:
        domain: The domain of this step.
        next_domain: The domain after the impact (``x_plus`` is in its coordinates).
        t_start: Start time, s.
        t_impact: Impact time, s (located to :data:`synth.sim.hybrid.EVENT_XTOL`).
        x_start: State at ``t_start``, ``(n_x,)``.
        x_minus: Pre-impact state at ``t_impact``, ``(n_x,)`` (``s(x_minus) ~ 0``).
        x_plus: Post-impact state, next domain's coordinates, ``(n_x,)``.
        impulse: Impulse on the new stance foot, N s, ``(n_t,)`` (model translation axes).
        sigma_minus: Swing-foot normal velocity just before the impact, m/s (< 0).
        min_normal_force: Smallest sampled stance-foot normal force (world z), N.
        max_friction_ratio: Largest sampled ``|F_t| / F_n`` of the stance foot.
        max_torque: Largest sampled ``|u|`` the plant received, N m (an observer loop's
            feedback acts at the estimate); 0 for the unforced model.
        min_clearance: Smallest swing-foot height over the middle half of the step
            ``[t_start + T/4, t_start + 3T/4]``, m; negative for the mid-stance dip of
            straight-legged walkers (see :mod:`synth.sim.hybrid`).
        ground_crossings: Times (s) at which the swing foot went below the ground
            without an impact (outside the impact region or within ``min_time``) or came
            back above it (``s = LIFT_OFF_HEIGHT`` of :mod:`synth.sim.hybrid`; the first
            entry is usually the lift-off right after the previous impact).
        trajectory: Dense state trajectory on ``[t_start, t_impact]``.
        beta: The event update's correction of this step's phase curve (rad,
            ``(m_beta,)``; :class:`synth.control.event.EventUpdate`), ``None`` without one.
    """

    domain: str
    next_domain: str
    t_start: float
    t_impact: float
    x_start: Array
    x_minus: Array
    x_plus: Array
    impulse: Array
    sigma_minus: float
    min_normal_force: float
    max_friction_ratio: float
    max_torque: float
    min_clearance: float
    ground_crossings: tuple[float, ...]
    trajectory: DenseTrajectory
    beta: Array | None = None

    @property
    def duration(self) -> float:
        """Step duration ``t_impact - t_start``, s."""
        return self.t_impact - self.t_start


@dataclass(frozen=True, eq=False)
class Simulation:
    """Result of :func:`simulate`.

    Attributes:
        steps: One record per impact, in order.
        domain: The domain after the last impact.
        x: The post-impact state after the last impact (start of the next step), ``(n_x,)``.
        t: Time of the last impact, s.
    """

    steps: tuple[StepRecord, ...]
    domain: str
    x: Array
    t: float

    def sample(self, dt: float) -> tuple[Array, Array, Array]:
        """Sample all steps on a grid of spacing ``dt`` (s) plus each step's end.

        Returns:
            ``(t (K,), x (K, n_x), step (K,))``: times, states (pre-impact at each step's
            end) and the index of the step each sample belongs to.
        """
        ts, xs, idx = [], [], []
        for i, rec in enumerate(self.steps):
            t = np.append(np.arange(rec.t_start, rec.t_impact, dt), rec.t_impact)
            ts.append(t)
            xs.append(rec.trajectory(t).T)
            idx.append(np.full(t.size, i))
        return np.concatenate(ts), np.concatenate(xs), np.concatenate(idx)
