r"""The stance-foot contact checks of a step: samples, the first violation, the statistics.

The stance foot is a pin while its normal force is positive and the tangential force is
inside the friction cone, ``F_n >= 0`` and ``|F_t| <= mu F_n``; the impact's impulse on
the new stance foot must push and lie inside the cone too
(:meth:`ContactCheck.check_impulse`). The forces are checked on every integration
segment of :mod:`synth.sim.hybrid` once it is done, at the integrator's mesh points and,
inside the integrator steps longer than ``sample_dt``, on the dense output at a uniform
grid of that spacing (:func:`contact_sample_times`): no two samples are further apart
than ``sample_dt``. The first violation is located by ``brentq`` on the violated margin
between its sample and the one before, and raised as ``ContactInfeasible``; pushes are
included (the accelerations carry them and the ground reaction excludes their force).
Until then the samples' extremes accumulate in a :class:`ContactStatistics` (the step's
``min_normal_force``, ``max_friction_ratio``, ``max_torque`` and its sampled swing-foot
heights). Units: s, m, N, N s, N m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq

from synth.errors import ContactInfeasible
from synth.sim.routes import GroundEvent, PythonLoop, Route

__all__ = [
    "FAILED_SEGMENT_FRACTIONS",
    "ContactCheck",
    "ContactStatistics",
    "contact_sample_times",
]

Array = np.ndarray
#: Fractions of a segment whose integrator failed that are integrated again, in turn,
#: for the contact check the failure skipped (:meth:`ContactCheck.before_failure`).
FAILED_SEGMENT_FRACTIONS = (0.99, 0.9, 0.5)


@dataclass
class ContactStatistics:
    """The contact samples of one step so far (extremes over the samples that held).

    Attributes:
        min_normal_force: Smallest stance-foot normal force, N (``inf`` before any).
        max_friction_ratio: Largest ``|F_t| / F_n`` (``inf`` where ``F_n <= 0``).
        max_torque: Largest ``max |u|`` the plant received, N m.
        heights: ``(t, s)`` of every sample: time (s) and swing-foot height (m).
    """

    min_normal_force: float = np.inf
    max_friction_ratio: float = 0.0
    max_torque: float = 0.0
    heights: list[tuple[float, float]] = field(default_factory=list)

    def add(self, fn: Array, ratio: Array, torque: Array) -> None:
        """Fold samples ``(N,)`` of the normal force, friction ratio and torque in."""
        if fn.size:
            self.min_normal_force = min(self.min_normal_force, float(fn.min()))
            self.max_friction_ratio = max(self.max_friction_ratio, float(ratio.max()))
            self.max_torque = max(self.max_torque, float(torque.max()))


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


class ContactCheck:
    """The contact checks of one domain's step on ``route``.

    Args:
        route: The route integrating the step (its contact samples).
        loop: The closed loop in Python (the margins between samples).
        mu: Friction coefficient; ``None``: friction not checked.
        sample_dt: Largest gap between samples, s (:func:`contact_sample_times`).
        xtol: Absolute tolerance (s) of a violation's time.
    """

    def __init__(
        self, route: Route, loop: PythonLoop, mu: float | None, sample_dt: float | None,
        xtol: float,
    ) -> None:  # fmt: skip
        self.route, self.loop = route, loop
        self.mu, self.sample_dt, self.xtol = mu, sample_dt, xtol
        axes = list(loop.model.meta.get("translation_axes", []))
        #: Index of the impulse's normal component (z, else the last translation axis).
        self.normal_axis = axes.index("z") if "z" in axes else len(axes) - 1

    def check_impulse(self, impulse: Array, t: float, x: Array) -> None:
        """Check the impact impulse ``(n_t,)`` N s at ``(t, x)`` on the new stance foot.

        Raises:
            ContactInfeasible: The ground would pull (``I_n <= 0``) or the impulse is
                outside the friction cone (``|I_t| > mu I_n``).
        """
        i_n = float(impulse[self.normal_axis])
        i_t = float(np.linalg.norm(np.delete(impulse, self.normal_axis)))
        if i_n <= 0.0:
            problem = f"impact impulse normal component {i_n:.6g} N s <= 0 (the ground would pull)"
        elif self.mu is not None and i_t > self.mu * i_n:
            problem = (
                f"impact impulse outside the friction cone: |I_t| = {i_t:.6g} N s > "
                f"mu I_n = {self.mu:g} * {i_n:.6g} N s"
            )
        else:
            return
        raise ContactInfeasible(self.loop.model.name, self.loop.domain, t, problem, x)

    def check(
        self, sol: Any, a: float, b: float, t0: float, stats: ContactStatistics, forces: Array
    ) -> None:
        """Check ``[a, b]`` of a segment's dense output ``sol`` of the step begun at ``t0``.

        ``forces``: the segment's pushes ``(3 k,)`` N. The samples are added to
        ``stats``; the first violation, or a feedback failure before it, is raised.

        Raises:
            ContactInfeasible: ``F_n < 0`` or ``|F_t| > mu F_n``, at the located time.
            SynthError: The feedback's own error at a sample (singular decoupling).
        """
        times = contact_sample_times(np.asarray(sol.ts, dtype=float), a, b, t0, self.sample_dt)
        s, fn, ft, torque, singular = self.route.contact_samples(sol, times, forces)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(fn > 0, ft / fn, np.inf)
        bad = fn < 0.0
        if self.mu is not None:
            bad |= ft > self.mu * fn
        first_bad = int(np.argmax(bad)) if bad.any() else None
        if singular is not None and (first_bad is None or singular[0] <= first_bad):
            raise singular[1]
        stats.heights.extend(zip(times.tolist(), s.tolist(), strict=False))
        if first_bad is None:
            stats.add(fn, ratio, torque)
            return
        i = first_bad
        t = float(times[i])
        prev = float(times[i - 1]) if i > 0 else None
        bad_n = bool(fn[i] < 0.0)
        mu = self.mu if self.mu is not None else 0.0

        def margin(tt: float, normal: bool = bad_n, mu_: float = mu) -> float:
            n_, t_, _u = self.loop.contact(tt, sol(tt), forces)
            return n_ if normal else mu_ * n_ - t_

        te = t
        if prev is not None and margin(prev) > 0.0 > margin(t):
            te = float(brentq(margin, prev, t, xtol=self.xtol))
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
        raise ContactInfeasible(self.loop.model.name, self.loop.domain, te, msg, sol(te))

    def before_failure(
        self, t_seg: float, t_fail: float, x_seg: Array, events: tuple[GroundEvent, ...],
        above: bool, t0: float, stats: ContactStatistics, forces: Array,
    ) -> None:  # fmt: skip
        """Raise the contact error that came before an integrator failure at ``t_fail``.

        The contact is checked on a segment's dense output once the segment is done, and
        a failed segment has none: a walker that slipped or lifted its stance foot and
        then diverged would be reported as an integrator failure. The segment from
        ``(t_seg, x_seg)`` (its ``events``, ``above`` and ``forces``) is integrated again
        to the first of ``FAILED_SEGMENT_FRACTIONS`` of ``[t_seg, t_fail]`` that
        integrates, and checked; nothing is raised when none does or its contact holds.
        """
        for fraction in FAILED_SEGMENT_FRACTIONS:
            t_stop = t_seg + fraction * (t_fail - t_seg)
            if not t_stop > t_seg:
                return
            sol = self.route.segment(t_seg, t_stop, x_seg, events, above, forces)
            if sol.status >= 0 and sol.sol is not None:
                self.check(sol.sol, t_seg, float(sol.t[-1]), t0, stats, forces)
                return
