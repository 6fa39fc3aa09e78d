"""The phasing variable along a trajectory: monotonicity and q*(tau) from the orbit itself.

Assumption 4 of the paper needs the orbit to solve the closed loop for *every* controller
parameter. With z = H (q - q*(tau)) this holds when q*(tau) is the orbit's own
configuration as a function of phase, so q*(tau) is built from the orbit: the orbit is
sampled at the Chebyshev points of the phase range (each time t_k found by root finding
tau(x(t_k)) = tau_k on the dense solution) and interpolated there. The interpolation
error is measured on a finer set of phases and reported, never assumed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev
from scipy.optimize import brentq

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import PhaseCurve

__all__ = ["PhaseNotMonotone", "PhaseFit", "check_phase_monotone", "phase_curve_from_trajectory"]

#: Time resolution of the root finding for t(tau), s (well below integrator accuracy).
TIME_XTOL = 1e-14


class PhaseNotMonotone(ValueError):
    """tau is not strictly monotone along a step, so q*(tau) is not a function."""


def check_phase_monotone(
    model: GeneratedModel,
    domain: str,
    x_of_t: Callable[[float], np.ndarray],
    t0: float,
    t1: float,
    samples: int = 400,
) -> float:
    """Check that tau(x(t)) is strictly monotone on [t0, t1]; return min |dtau/dt| (rad/s).

    Raises:
        PhaseNotMonotone: naming the domain and time where dtau/dt changes sign.
    """
    rates = []
    times = np.linspace(t0, t1, samples)
    for t in times:
        _, dtau, _ = model.phase_terms(domain, x_of_t(t))
        x = x_of_t(t)
        rates.append(float(dtau @ x[model.n_q :]))
    rates_arr = np.array(rates)
    sign = np.sign(rates_arr[0])
    bad = np.nonzero(np.sign(rates_arr) != sign)[0]
    if sign == 0 or bad.size:
        t_bad = times[bad[0]] if bad.size else t0
        raise PhaseNotMonotone(
            f"{model.name}: phase of domain {domain!r} is not strictly monotone "
            f"(dtau/dt changes sign near t = {t_bad:.6f} s)"
        )
    return float(np.min(np.abs(rates_arr)))


@dataclass(frozen=True)
class PhaseFit:
    """A phase curve and how well it reproduces the trajectory it came from.

    Attributes:
        curve: The Chebyshev representation of q*(tau).
        max_error: Largest |q*(tau(t)) - q(t)| over the check samples (rad).
        max_velocity_error: Largest |q*'(tau) dtau/dt - dq(t)| there (rad/s): the
            controller uses the derivative of the series, which is less accurate.
        min_phase_rate: Smallest |dtau/dt| along the step (rad/s).
    """

    curve: PhaseCurve
    max_error: float
    max_velocity_error: float
    min_phase_rate: float


def phase_curve_from_trajectory(
    model: GeneratedModel,
    domain: str,
    x_of_t: Callable[[float], np.ndarray],
    t0: float,
    t1: float,
    degree: int,
    check_samples: int = 301,
    acceleration: Callable[[np.ndarray], np.ndarray] | None = None,
) -> PhaseFit:
    """q*(tau) of one step of a trajectory by Chebyshev interpolation in phase.

    Args:
        model: The model.
        domain: The step's domain.
        x_of_t: Dense solution x(t) (n_x,) on [t0, t1] (s).
        t0: Start of the step (just after the impact), s.
        t1: End of the step (the impact), s.
        degree: Degree of the Chebyshev series.
        check_samples: Phases at which the fit error is measured.
        acceleration: ``x -> dx/dt`` of the trajectory's dynamics. When given, the series
            of d2q*/dtau2 is interpolated from the orbit's own rates,
            (ddq - q*' tau_ddot) / tau_dot^2 with q*' = dq / tau_dot, and integrated
            twice (constants fitted to q and q*' at the nodes). Its derivatives are then
            exact, and round-off in the coefficients is not amplified by the ~K^4 of
            differentiating an interpolant of q* twice.

    Returns:
        The fitted curve with its measured error.
    """
    rate = check_phase_monotone(model, domain, x_of_t, t0, t1)
    n = model.n_q

    def tau(t: float) -> float:
        return model.phase(domain, x_of_t(t)[:n])

    tau0, tau1 = tau(t0), tau(t1)

    def time_of(target: float) -> float:
        return float(brentq(lambda t: tau(t) - target, t0, t1, xtol=TIME_XTOL, maxiter=200))

    nodes = PhaseCurve.nodes(tau0, tau1, degree)
    x_nodes = np.array([x_of_t(time_of(tk)) for tk in nodes])
    if acceleration is None:
        curve = PhaseCurve.interpolate(tau0, tau1, x_nodes[:, :n])
    else:
        curve = _integrated_curve(model, domain, tau0, tau1, nodes, x_nodes, acceleration)
    error = velocity_error = 0.0
    for t in np.linspace(t0, t1, check_samples):
        x = x_of_t(t)
        tau_t, dtau, _ = model.phase_terms(domain, x)
        qs, dqs, _ = curve(tau_t)
        error = max(error, float(np.max(np.abs(qs - x[:n]))))
        velocity_error = max(
            velocity_error, float(np.max(np.abs(dqs * float(dtau @ x[n:]) - x[n:])))
        )
    return PhaseFit(curve, error, velocity_error, rate)


def _integrated_curve(
    model: GeneratedModel,
    domain: str,
    tau0: float,
    tau1: float,
    nodes: np.ndarray,
    x_nodes: np.ndarray,
    acceleration: Callable[[np.ndarray], np.ndarray],
) -> PhaseCurve:
    """q*(tau) whose second derivative interpolates the orbit's (see the caller)."""
    n = model.n_q
    a = 2.0 / (tau1 - tau0)  # ds/dtau
    s = a * (nodes - 0.5 * (tau0 + tau1))
    first, second = [], []
    for x in x_nodes:
        _, dtau, bias = model.phase_terms(domain, x)
        ddq = acceleration(x)[n : 2 * n]
        rate = float(dtau @ x[n : 2 * n])
        d1 = x[n : 2 * n] / rate
        first.append(d1)
        second.append((ddq - d1 * (float(dtau @ ddq) + bias)) / rate**2)
    K = len(nodes)
    G = chebyshev.chebfit(s, np.array(second) / a**2, K - 1)  # d2q/ds2, (K, n)
    F1 = chebyshev.chebint(G, lbnd=0.0)  # dq/ds up to a constant
    F1[0] += np.mean(np.array(first) / a - chebyshev.chebval(s, F1).T, axis=0)
    F0 = chebyshev.chebint(F1, lbnd=0.0)  # q up to a constant
    F0[0] += np.mean(x_nodes[:, :n] - chebyshev.chebval(s, F0).T, axis=0)
    return PhaseCurve(float(tau0), float(tau1), np.ascontiguousarray(F0.T))
