"""The exact closed-loop periodic orbit of a gait, invariant for every controller parameter.

A gait from trajectory optimization solves the dynamics only to collocation accuracy.
``closed_loop_orbit`` turns it into an exact solution of the closed loop:

1. A smooth q*(tau) is fitted to the optimized gait (least squares, matched at the
   step ends), and the virtual-constraint controller with H = B^T (outputs = actuated
   joints, the paper's xi_0) is built on it.
2. The period-one orbit of that closed loop is found by multiple-shooting Newton on the
   half-stride map P(x) = S Delta(phi(x)) on the post-impact surface (S the left/right
   mirror for two-domain symmetric gaits, the identity when the impact relabels legs).
3. q*(tau) of *every* coordinate is re-interpolated from this orbit (``synth.gaits.phase``), so
   z = H (q - q*(tau)) vanishes on the orbit for every H: the orbit is a solution of the
   closed loop for every xi (paper Assumption 4), up to the measured interpolation error.

Two exactness measures are computed and returned: (a) the periodicity
error of one full stride from x* with the final controller, and (b) the largest
|Gamma(x*(t), xi) - u*(t)| over the orbit for seeded random xi. The result is a
:class:`~synth.gaits.orbit.ClosedLoopOrbit` (the value type and its file:
:mod:`synth.gaits.orbit`).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.polynomial import chebyshev
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import PhaseCurve, VirtualConstraintController
from synth.cycle import Section, curves_for_cycle, domain_cycle, stride_mirror, xi_for_cycle
from synth.errors import FixedPointNotConverged, HybridSimulationError
from synth.gaits.gait import Gait
from synth.gaits.orbit import ORBIT_ATOL, ORBIT_RTOL, ClosedLoopOrbit
from synth.gaits.phase import PhaseFit, phase_curve_from_trajectory
from synth.sim.hybrid import simulate

__all__ = ["closed_loop_orbit", "measure_exactness"]

#: Newton stops when the half-stride map moves the state by less than this (rad, rad/s).
NEWTON_TOL = 1e-11
#: Central-difference step of Newton's Jacobian (rad, rad/s).
NEWTON_EPS = 1e-6
#: Refitting stops once q*(tau) and its rate reproduce the orbit to this (rad, rad/s).
FIT_TOL = 1e-11
#: ... and the rate q*'(tau) dtau/dt (rad/s): a derivative of the series, one digit or two less.
FIT_RATE_TOL = 1e-9
#: Spread of the random output matrices of the invariance measure around B^T.
XI_SPREAD = 0.5
#: Random xi whose decoupling matrix is worse conditioned on the orbit are redrawn: the
#: torque error then measures (L_g L_f z)^-1 amplifying round-off, not invariance.
XI_MIN_RCOND = 1e-3
#: Friction coefficient the orbit must respect by default (as in the gait optimization).
FRICTION = 0.6


def _log(message: str) -> None:
    print(f"  orbit: {message}", file=sys.stderr, flush=True)


def _gait_spline(model: GeneratedModel, gait: Any) -> CubicHermiteSpline:
    """x(t) of the optimized gait: Hermite interpolation of its nodes and derivatives."""
    t = np.asarray(gait.t)
    x = np.asarray(gait.x)
    domain = gait.domains[0]
    dx = np.array([model.dynamics(domain, xk, gait.u_at(tk)) for tk, xk in zip(t, x, strict=True)])
    return CubicHermiteSpline(t - t[0], x, dx, axis=0)


def _initial_curve(model: GeneratedModel, gait: Any, degree: int) -> PhaseCurve:
    """A smooth q*(tau): least-squares Chebyshev series of the gait's nodes in phase.

    The optimized gait has kinks where torque bounds switch on and off; interpolating it
    exactly would give rates of q*(tau) far off at the step ends and a first closed
    loop far from the gait. A low degree smooths them, and q* and dq*/dtau are matched
    exactly at both ends of the step: the post-impact state then lies on the output's
    zero set (no torque transient after the impact). The refits make q*(tau) exact.
    """
    domain = gait.domains[0]
    n = model.n_q
    x = np.asarray(gait.x)
    tau = np.array([model.phase(domain, xk[:n]) for xk in x])
    t0, t1 = float(tau[0]), float(tau[-1])
    ds = 2.0 / (t1 - t0)
    s = ds * (tau - 0.5 * (t0 + t1))
    V = chebyshev.chebvander(s, degree)  # (N, K)
    # Value and slope rows of the basis at s = -1 and s = +1 (dT_k/ds = +-k^2 there).
    k = np.arange(degree + 1)
    ends = [(0, -1.0), (-1, 1.0)]
    A = np.vstack(
        [np.array([se**kk for kk in k]) for _, se in ends]
        + [np.array([se ** (kk + 1) * kk**2 for kk in k]) for _, se in ends]
    )
    rates = []
    for idx, _ in ends:
        _, dtau, _ = model.phase_terms(domain, x[idx])
        rates.append(x[idx, n:] / float(dtau @ x[idx, n:]) / ds)  # dq/ds at the end
    b = np.vstack([x[0, :n], x[-1, :n], rates[0], rates[1]])
    K = degree + 1
    kkt = np.block([[V.T @ V, A.T], [A, np.zeros((4, 4))]])
    rhs = np.vstack([V.T @ x[:, :n], b])
    coefficients = np.linalg.solve(kkt, rhs)[:K].T
    return PhaseCurve(t0, t1, np.ascontiguousarray(coefficients))


def _flow_solution(
    controller: VirtualConstraintController, domain: str, x: np.ndarray, h: float
) -> Any:
    """Closed-loop solution over ``[0, h]`` s from ``x`` (no events), DOP853, dense."""
    sol = solve_ivp(
        lambda _t, xx: controller.rhs(domain, xx),
        (0.0, h),
        x,
        method="DOP853",
        rtol=ORBIT_RTOL,
        atol=ORBIT_ATOL,
        dense_output=True,
    )
    if not sol.success:
        raise FixedPointNotConverged(f"closed-loop flow failed in domain {domain!r}: {sol.message}")
    return sol


def _flow(
    controller: VirtualConstraintController, domain: str, x: np.ndarray, h: float
) -> np.ndarray:
    """Closed-loop state after ``h`` seconds from ``x``."""
    return np.asarray(_flow_solution(controller, domain, x, h).y[:, -1])


@dataclass(frozen=True)
class _ShotOrbit:
    """One step of an orbit assembled from shooting segments (times from 0, s)."""

    pieces: list[Any]
    h: float
    last: Any  # StepRecord of the final segment, started at t = 0
    x_plus: np.ndarray

    @property
    def duration(self) -> float:
        return len(self.pieces) * self.h + self.last.t_impact - self.last.t_start

    def __call__(self, t: float) -> np.ndarray:
        k = min(int(t // self.h), len(self.pieces))
        if k < len(self.pieces):
            return np.asarray(self.pieces[k].sol(t - k * self.h))
        return np.asarray(self.last.trajectory(self.last.t_start + t - k * self.h))


def _shooting_fixed_point(
    model: GeneratedModel,
    domain: str,
    ctl: VirtualConstraintController,
    S_x: np.ndarray,
    section: Section,
    guesses: list[np.ndarray],
    h: float,
    half_map: Any,
    outer: int,
) -> tuple[list[np.ndarray], _ShotOrbit, list[float]]:
    """Newton's method on the multiple-shooting equations of the half-stride orbit.

    Unknowns: section coordinates z of the post-impact state x_0 and the segment
    starts x_1..x_{N-1}. Equations: x_k = phi_h(x_{k-1}) and
    coords(S Delta(phi_guard(x_{N-1}))) = z. Jacobian blocks by central differences.
    """
    N = len(guesses)
    n_x = model.n_x
    z = section.coords(guesses[0])
    xs = [section.state(z)] + [np.array(g, dtype=float) for g in guesses[1:]]
    size = (n_x - 1) + (N - 1) * n_x

    def residual(xs: list[np.ndarray], z: np.ndarray) -> tuple[np.ndarray, Any]:
        parts = [xs[k] - _flow(ctl, domain, xs[k - 1], h) for k in range(1, N)]
        run = half_map(xs[-1], ctl)
        parts.append(section.coords(S_x @ run.x) - z)
        return np.concatenate(parts), run

    r, run = residual(xs, z)
    history = []
    for _ in range(25):
        res = float(np.max(np.abs(r)))
        history.append(res)
        _log(f"refit {outer}: shooting residual {res:.3e}")
        if res <= NEWTON_TOL:
            pieces = [_flow_solution(ctl, domain, xs[k], h) for k in range(N - 1)]
            return xs, _ShotOrbit(pieces, h, run.steps[0], run.x), history
        J = np.zeros((size, size))
        # Column blocks: unknown z (n_x - 1), then x_1..x_{N-1} (n_x each).
        T0 = section.tangent(xs[0])

        def block(fun: Any, x: np.ndarray) -> np.ndarray:
            cols = []
            for i in range(n_x):
                e = np.zeros(n_x)
                e[i] = NEWTON_EPS
                cols.append((fun(x + e) - fun(x - e)) / (2 * NEWTON_EPS))
            return np.array(cols).T

        for k in range(1, N):
            row = (k - 1) * n_x
            Phi = block(lambda xx: _flow(ctl, domain, xx, h), xs[k - 1])
            if k == 1:
                J[row : row + n_x, : n_x - 1] = -Phi @ T0
            else:
                col = (n_x - 1) + (k - 2) * n_x
                J[row : row + n_x, col : col + n_x] = -Phi
            col = (n_x - 1) + (k - 1) * n_x
            J[row : row + n_x, col : col + n_x] = np.eye(n_x)
        row = (N - 1) * n_x
        last = block(lambda xx: section.coords(S_x @ half_map(xx, ctl).x), xs[-1])
        J[row:, size - n_x :] += last if N > 1 else last @ T0
        J[row:, : n_x - 1] -= np.eye(n_x - 1)
        step = np.linalg.solve(J, -r)
        for _ in range(8):  # backtracking on the max-norm of the residual
            z_try = z + step[: n_x - 1]
            xs_try = [section.state(z_try)] + [
                xs[k] + step[(n_x - 1) + (k - 1) * n_x : (n_x - 1) + k * n_x] for k in range(1, N)
            ]
            try:
                r_try, run_try = residual(xs_try, z_try)
                ok = float(np.max(np.abs(r_try))) < res
            except (HybridSimulationError, FixedPointNotConverged):
                ok = False
            if ok:
                break
            step = step / 2
        else:
            raise FixedPointNotConverged(
                f"{model.name}: multiple-shooting Newton stalled at residual {res:.3e} "
                f"(refit {outer})"
            )
        z, xs, r, run = z_try, xs_try, r_try, run_try
        if len(history) >= 4 and history[-1] > 0.5 * history[-4]:
            raise FixedPointNotConverged(
                f"{model.name}: multiple-shooting Newton is not converging (residuals "
                f"{history[-4]:.2e} -> {history[-1]:.2e}, refit {outer})"
            )
    raise FixedPointNotConverged(
        f"{model.name}: multiple-shooting Newton did not reach {NEWTON_TOL:g} "
        f"(residual {history[-1]:.3e}, refit {outer})"
    )


def closed_loop_orbit(
    model: GeneratedModel,
    gait: Gait,
    *,
    degree: int = 60,
    samples: int = 200,
    invariance_trials: int = 10,
    seed: int = 0,
    mu: float | None = None,
    max_refits: int = 4,
    segments: int = 10,
    initial_degrees: tuple[int | None, ...] = (10, None),
) -> ClosedLoopOrbit:
    """The exact closed-loop orbit of ``gait`` (see the module docstring).

    Args:
        model: The generated model the gait belongs to.
        gait: A ``synth.gaits.gait.Gait`` (t, x, u of the first domain, domains).
        degree: Degree of the Chebyshev series of q*(tau).
        samples: Orbit samples for the invariance measure and stored samples.
        invariance_trials: Number of seeded random xi in the invariance measure.
        seed: Seed of those xi.
        mu: Friction coefficient checked on the converged orbit (None: not checked).
        max_refits: Orbit-refit rounds at most (each: fixed point, then q*(tau) from it).
        segments: Shooting segments per step for Newton's method.
        initial_degrees: First controllers to try, in order: ``None`` interpolates the
            optimized gait, an integer is the degree of a least-squares series.

    Returns:
        The orbit with its measured periodicity and invariance errors.
    """
    domain = gait.domains[0]
    S_x = stride_mirror(model, domain)
    H0 = model.B.T
    xi0 = xi_for_cycle(model, domain, H0)

    # Newton's iterates may leave the friction cone on their way: friction (mu) is
    # checked on the converged orbit only; unilateral contact is checked throughout.
    def controller_for(curve: PhaseCurve) -> VirtualConstraintController:
        return VirtualConstraintController(
            model=model, curves=curves_for_cycle(model, domain, curve), xi=xi0
        )

    def half_map(x: np.ndarray, controller: VirtualConstraintController) -> Any:
        return simulate(
            model=model,
            controller=controller,
            domain=domain,
            x0=x,
            steps=1,
            rtol=ORBIT_RTOL,
            atol=ORBIT_ATOL,
            mu=None,
        )

    section = Section.at(model, domain, np.asarray(gait.x[0]))
    # Multiple shooting: the zero dynamics of a 3D walker amplify errors ~1e4 over a
    # step, far too much for Newton on the single-shooting map. Segment starts come
    # from the optimized gait at equal times; the last segment runs to the impact.
    h = float(gait.step_time) / segments
    spline = _gait_spline(model, gait)
    guesses0 = [spline(k * h) for k in range(segments)]
    residuals: list[float] = []
    fit: PhaseFit | None = None
    # The first controller: a smooth least-squares q*(tau) through the optimized gait
    # (matched at the step ends), else the interpolant of the gait. Gaits with kinks may
    # have no closed-loop orbit near their interpolant; for others the smooth series may
    # lead to an orbit that loses contact.
    for attempt, initial in enumerate(initial_degrees):
        curve = (
            phase_curve_from_trajectory(
                model, domain, spline, 0.0, float(gait.step_time), min(degree, 40)
            ).curve
            if initial is None
            else _initial_curve(model, gait, initial)
        )
        ctl = controller_for(curve)
        try:
            guesses, shot, res_list = _shooting_fixed_point(
                model, domain, ctl, S_x, section, guesses0, h, half_map, 0
            )
            # The whole step must keep contact (and friction, when mu is given).
            simulate(model, ctl, domain, guesses[0], rtol=ORBIT_RTOL, atol=ORBIT_ATOL, mu=mu)
            break
        except (FixedPointNotConverged, HybridSimulationError) as exc:
            if attempt == len(initial_degrees) - 1:
                raise
            _log(f"initial q*(tau) {initial or 'interpolated'} failed ({exc}); next")
    residuals += res_list
    for outer in range(max_refits + 1):
        if outer > 0:
            guesses, shot, res_list = _shooting_fixed_point(
                model, domain, ctl, S_x, section, guesses, h, half_map, outer
            )
            residuals += res_list
        x = guesses[0]
        fit = phase_curve_from_trajectory(
            model,
            domain,
            shot,
            0.0,
            shot.duration,
            degree,
            acceleration=partial(ctl.rhs, domain),
        )
        _log(
            f"refit {outer}: q*(tau) error {fit.max_error:.2e} rad, "
            f"velocity {fit.max_velocity_error:.2e} rad/s (degree {degree})"
        )
        # q*(tau) from this orbit: the next orbit differs from it only by the post-impact
        # transient of z, which shrinks with the fit error.
        ctl_used = ctl
        ctl = controller_for(fit.curve)
        if fit.max_error <= FIT_TOL and fit.max_velocity_error <= FIT_RATE_TOL:
            break
        guesses = [shot(k * h) for k in range(segments)]
    assert fit is not None
    times = np.linspace(0.0, shot.duration, samples)
    x_samples = np.array([shot(t) for t in times])
    # The orbit's own torques: those of the controller that generated it.
    u_samples = np.array([ctl_used.control(domain, xs) for xs in x_samples])
    final = ctl
    # L_g L_f z must be invertible along the whole orbit (raises naming the phase if not).
    rcond = final.check_decoupling(domain, x_samples)
    periodicity, invariance = measure_exactness(
        model, final, domain, x, x_samples, u_samples, trials=invariance_trials, seed=seed, mu=mu
    )
    _log(f"periodicity error {periodicity:.2e}, invariance error {invariance:.2e} (relative)")
    orbit = ClosedLoopOrbit(
        controller=final,
        domain=domain,
        x0=x,
        step_time=shot.duration,
        fit=fit,
        newton_residuals=tuple(residuals),
        periodicity_error=periodicity,
        invariance_error=invariance,
        decoupling_rcond=rcond,
        gait_hash=gait.fingerprint,
    )
    return orbit


def measure_exactness(
    model: GeneratedModel,
    controller: VirtualConstraintController,
    domain: str,
    x0: np.ndarray,
    x_samples: np.ndarray,
    u_samples: np.ndarray,
    *,
    trials: int = 10,
    seed: int = 0,
    mu: float | None = None,
) -> tuple[float, float]:
    """The two exactness measures of an orbit (both relative, dimensionless).

    Args:
        model: The model.
        controller: The controller holding the orbit (xi_0 = actuated selection).
        domain: First domain of the cycle.
        x0: Post-impact state on the orbit ``(n_x,)``.
        x_samples: Orbit states of the first step ``(N, n_x)``.
        u_samples: The orbit's torques there ``(N, n_u)`` (N m).
        trials: Number of seeded random xi = vec(B^T + XI_SPREAD W), W standard normal,
            kept when L_g L_f z stays well conditioned on the orbit (reciprocal condition
            number >= XI_MIN_RCOND); others are redrawn.
        seed: Seed of the xi.
        mu: Friction coefficient checked in the stride simulation.

    Returns:
        ``(a, b)``: (a) ||P_stride(x0) - x0||_inf / max|x| for one full stride of the
        closed loop; (b) max over the samples and xi of |Gamma(x, xi) - u| / max|u|.
    """
    cycle = len(domain_cycle(model, domain))
    stride = simulate(
        model, controller, domain, x0, steps=cycle, rtol=ORBIT_RTOL, atol=ORBIT_ATOL, mu=mu
    )
    periodicity = float(np.max(np.abs(stride.x - x0))) / float(np.max(np.abs(x_samples)))
    rng = np.random.default_rng(seed)
    H0 = model.B.T
    worst = 0.0
    accepted = 0
    while accepted < trials:
        xi = (H0 + XI_SPREAD * rng.standard_normal(H0.shape)).ravel(order="F")
        results = [controller.evaluate(domain, xs, xi) for xs in x_samples]
        rcond = min(1.0 / float(np.linalg.cond(r["decoupling"])) for r in results)
        if rcond < XI_MIN_RCOND:
            continue  # near-singular L_g L_f z: measures conditioning, not invariance
        accepted += 1
        for r, us in zip(results, u_samples, strict=True):
            worst = max(worst, float(np.max(np.abs(r["u"] - us))))
    return periodicity, worst / float(np.max(np.abs(u_samples)))
