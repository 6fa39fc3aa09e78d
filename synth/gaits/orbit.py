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
|Gamma(x*(t), xi) - u*(t)| over the orbit for seeded random xi.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import chebyshev
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import PhaseCurve, VirtualConstraintController
from synth.cycle import Section, curves_for_cycle, domain_cycle, stride_mirror, xi_for_cycle
from synth.errors import FixedPointNotConverged, HybridSimulationError
from synth.gaits.gait import Gait, gait_path
from synth.gaits.phase import PhaseFit, phase_curve_from_trajectory
from synth.persistence import DataFileError, read_json, write_json
from synth.sim.hybrid import simulate

__all__ = [
    "ClosedLoopOrbit",
    "closed_loop_orbit",
    "ORBIT_FILE",
    "OrbitFileError",
    "load_orbit",
    "orbit_path",
    "measure_exactness",
    "save_orbit",
]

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
#: Integration tolerances of every orbit computation (DOP853).
ORBIT_RTOL = 1e-12
ORBIT_ATOL = 1e-12


class OrbitFileError(DataFileError):
    """An orbit file is unreadable, malformed or made for another build (one line)."""


@dataclass(frozen=True, eq=False)
class ClosedLoopOrbit:
    """An exact period-one orbit of the closed loop and the controller that holds it.

    The one orbit type: :func:`closed_loop_orbit` computes it, :func:`save_orbit` writes
    it and :func:`load_orbit` reads it back (the file holds every field; the controller
    is rebuilt from the stored q*(tau) and gains).

    Attributes:
        controller: Virtual-constraint controller with q*(tau) taken from the orbit.
        domain: First domain of the cycle.
        x0: Post-impact state on the orbit at the start of ``domain`` ``(n_x,)``.
        step_time: Duration of one step (s); a stride is one step per domain.
        fit: Interpolation of q*(tau) from the orbit (errors measured).
        newton_residuals: ||P(x) - x||_inf per Newton iteration.
        periodicity_error: (a) ||P_stride(x0) - x0||_inf / ||x||_inf over the orbit.
        invariance_error: (b) max |Gamma(x*(t), xi) - u*(t)| / max |u*| over seeded xi.
        decoupling_rcond: Smallest reciprocal condition number of L_g L_f z on the orbit.
        gait_hash: :attr:`synth.gaits.gait.Gait.fingerprint` of the gait it was computed
            from (``load_orbit`` refuses the orbit once the stored gait has changed).
    """

    controller: VirtualConstraintController
    domain: str
    x0: np.ndarray
    step_time: float
    fit: PhaseFit
    newton_residuals: tuple[float, ...]
    periodicity_error: float = float("nan")
    invariance_error: float = float("nan")
    decoupling_rcond: float = float("nan")
    gait_hash: str = ""

    @property
    def model(self) -> GeneratedModel:
        """The model of the controller."""
        return self.controller.model

    @property
    def step_times(self) -> tuple[float, ...]:
        """Duration of each step of the cycle from ``domain`` (s), one per domain."""
        return (self.step_time,) * len(domain_cycle(self.model, self.domain))

    def samples(self, count: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, x, u)`` on the first step by re-simulating from ``x0`` (s, state, N m)."""
        run = simulate(
            model=self.controller.model,
            controller=self.controller,
            domain=self.domain,
            x0=self.x0,
            rtol=ORBIT_RTOL,
            atol=ORBIT_ATOL,
        )
        step = run.steps[0]
        t = np.linspace(step.t_start, step.t_impact, count)
        x = np.array([step.trajectory(tk) for tk in t])
        u = np.array([self.controller.control(self.domain, xk) for xk in x])
        return t - step.t_start, x, u

    @property
    def record(self) -> dict[str, Any]:
        """The JSON object of the orbit file (plain lists and floats)."""
        model = self.controller.model
        curve = self.fit.curve
        return {
            "format": 1,
            "model": model.name,
            "model_hash": model.meta["hash"],
            "gait_hash": self.gait_hash,
            "domain": self.domain,
            "x0": [float(v) for v in self.x0],
            "step_time": float(self.step_time),
            "tau_start": float(curve.tau_start),
            "tau_end": float(curve.tau_end),
            "degree": curve.degree,
            "coefficients": [[float(c) for c in row] for row in curve.coefficients],
            "gains": [float(g) for g in self.controller.gains],
            "fit_max_error": float(self.fit.max_error),
            "fit_max_velocity_error": float(self.fit.max_velocity_error),
            "min_phase_rate": float(self.fit.min_phase_rate),
            "newton_residuals": [float(r) for r in self.newton_residuals],
            "periodicity_error": float(self.periodicity_error),
            "invariance_error": float(self.invariance_error),
            "decoupling_rcond": float(self.decoupling_rcond),
        }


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


#: File name of a stored closed-loop orbit beside its generated model.
ORBIT_FILE = "orbit.json"


def orbit_path(model: GeneratedModel) -> Path:
    """Where the orbit of a generated model lives: ``<package_dir>/orbit.json``."""
    return Path(model.package_dir) / ORBIT_FILE


def save_orbit(orbit: ClosedLoopOrbit, path: Path | None = None) -> Path:
    """Write ``orbit`` as JSON (default :func:`orbit_path`); returns the path.

    The file is written atomically (a temporary file beside it, then ``os.replace``).
    """
    target = Path(path) if path is not None else orbit_path(orbit.controller.model)
    return write_json(target, orbit.record)


def load_orbit(model: GeneratedModel, path: Path | None = None) -> ClosedLoopOrbit:
    """Read an orbit written by :func:`save_orbit` and rebuild its controller.

    ``save_orbit(load_orbit(model, p), q)`` writes the same file as ``p``.

    Raises:
        OrbitFileError: One line naming the file and the field at fault (missing file,
            malformed field, or an orbit made for another build of the model).
    """
    source = Path(path) if path is not None else orbit_path(model)
    where = str(source)
    record = read_json(source, OrbitFileError)
    if not isinstance(record, dict):
        raise OrbitFileError(where, "top level", "must be a JSON object")
    key = "top level"
    try:
        key = "model_hash"
        if record[key] != model.meta["hash"]:
            raise OrbitFileError(
                where, key, f"made for another build of {model.name}", refresh="orbit"
            )
        key = "gait_hash"
        gait_hash = record[key]
        if not isinstance(gait_hash, str) or len(gait_hash) != 64:
            raise OrbitFileError(where, key, "must be the gait's 64-digit hash", refresh="orbit")
        gait_file = gait_path(model)
        if gait_file.is_file() and Gait.load(gait_file).fingerprint != gait_hash:
            raise OrbitFileError(
                where, key, f"computed from another gait than {gait_file}", refresh="orbit"
            )
        key = "coefficients"
        coefficients = np.array(record[key], dtype=float)
        if coefficients.ndim != 2 or coefficients.shape[0] != model.n_q:
            raise OrbitFileError(where, key, f"need {model.n_q} rows of equal length")
        key = "tau_start"
        tau_start = float(record[key])
        key = "tau_end"
        curve = PhaseCurve(tau_start, float(record[key]), coefficients)
        key = "domain"
        domain = str(record[key])
        if domain not in model.domains:
            raise OrbitFileError(where, key, f"{domain!r} is not a domain of {model.name}")
        key = "x0"
        x0 = np.array(record[key], dtype=float)
        if x0.shape != (model.n_x,):
            raise OrbitFileError(where, key, f"need {model.n_x} entries")
        key = "gains"
        gains = tuple(float(g) for g in record[key])
        if len(gains) != 2:
            raise OrbitFileError(where, key, "need two gains (k0, k1)")
        values = {}
        for key in (
            "step_time",
            "fit_max_error",
            "fit_max_velocity_error",
            "min_phase_rate",
            "periodicity_error",
            "invariance_error",
            "decoupling_rcond",
        ):
            values[key] = float(record[key])
        key = "newton_residuals"
        residuals = tuple(float(r) for r in record[key])
    except KeyError:
        raise OrbitFileError(where, key, "missing") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, OrbitFileError):
            raise
        raise OrbitFileError(where, key, f"malformed ({exc})") from None
    controller = VirtualConstraintController(
        model=model,
        curves=curves_for_cycle(model, domain, curve),
        xi=xi_for_cycle(model, domain, model.B.T),
        gains=(gains[0], gains[1]),
    )
    fit = PhaseFit(
        curve=curve,
        max_error=values["fit_max_error"],
        max_velocity_error=values["fit_max_velocity_error"],
        min_phase_rate=values["min_phase_rate"],
    )
    return ClosedLoopOrbit(
        controller=controller,
        domain=domain,
        x0=x0,
        step_time=values["step_time"],
        fit=fit,
        newton_residuals=residuals,
        periodicity_error=values["periodicity_error"],
        invariance_error=values["invariance_error"],
        decoupling_rcond=values["decoupling_rcond"],
        gait_hash=gait_hash,
    )
