"""The (H, L)-independent terms of the linearized closed loop along an orbit, from SX.

Per state of the orbit: the closed-loop field, ``F_x``, ``F_u``, ``G = N M^-1 B``, ``W``,
``Y``, ``Yd`` and the measurement Jacobian ``C`` (notation of
:mod:`synth.analysis.linearization`), evaluated by mapped calls, plus the closed-loop
field for the nominal integration. The large term function of an actuated model is
compiled (cached beside the model; its mapped calls are ~8x faster than CasADi's virtual
machine on biped3d, which dominated every linearization); the small ones (the measurement
Jacobian, the passive model) are plain SX graphs built once per process.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from modelgen.compiler import LARGE_FUNCTION_FLAGS
from modelgen.runtime import GeneratedModel
from synth.control.compiled import compiled_functions
from synth.control.virtual_constraints import chebyshev_series_function, compiled_closed_loop

__all__ = [
    "orbit_terms_function",
    "compiled_orbit_terms",
    "measurement_jacobian_function",
    "passive_terms_function",
    "node_terms",
    "mapped_outputs",
    "closed_loop_field",
]

Array = np.ndarray


#: SX functions of this process, by (model hash, kind, domain, measurement key): building
#: one (symbolic Jacobians of M and h) costs more than evaluating it on a whole mesh.
_SX_FUNCTIONS: dict[tuple[str, ...], ca.Function] = {}


def orbit_terms_function(model: GeneratedModel, domain: str, K: int) -> ca.Function:
    """SX ``(x, v, u, C, range, gains, p) -> (M, R_x, N, B_x, Y, Yd, r)``.

    At a state ``x`` with acceleration ``v = ddq`` ``(n_q,)`` and torques ``u``: ``M``
    ``(n_q, n_q)``; ``R_x = d(B u - h - M v)/dx`` at fixed ``(v, u)`` ``(n_q, n_x)`` (so
    ``d ddq/dx = M^-1 R_x``: the derivative of the dynamics without a symbolic solve);
    ``N = I - q*' dtau/dq``; ``B_x = d(N v + b)/dx`` at fixed ``v``, ``b = -(q*'' tau'^2 +
    q*' bias)`` (so ``d y''/dx = B_x + N d ddq/dx``); ``Y = dy/dx``, ``Yd = dy'/dx``
    ``(n_q, n_x)``; ``r = y'' + k1 y' + k0 y`` ``(n_q,)`` (zero on an exact orbit).
    A plain SX graph (derivatives of M and h in one direction each, no elimination);
    :func:`compiled_orbit_terms` is its compiled form.
    """
    n, m = model.n_q, model.n_u
    Fm = model.casadi
    x, v, u = ca.SX.sym("x", 2 * n), ca.SX.sym("v", n), ca.SX.sym("u", m)
    C, rng = ca.SX.sym("C", n * K), ca.SX.sym("range", 2)
    gains, p = ca.SX.sym("gains", 2), ca.SX.sym("p", 1)
    q, dq = x[:n], x[n:]
    M = Fm[f"M_{domain}"](q)
    residual = ca.mtimes(ca.DM(model.B), u) - Fm[f"h_{domain}"](q, dq, p) - ca.mtimes(M, v)
    tau, dtau, bias = Fm[f"phase_terms_{domain}"](q, dq)
    qs, dqs, ddqs = chebyshev_series_function(n, K)(tau, C, rng)
    tau_rate = ca.mtimes(dtau, dq)
    y = q - qs
    dy = dq - dqs * tau_rate
    N = ca.SX.eye(n) - ca.mtimes(dqs, dtau)
    ddy = ca.mtimes(N, v) - (ddqs * tau_rate**2 + dqs * bias)
    outs = [
        M,
        ca.jacobian(residual, x),
        N,
        ca.jacobian(ddy, x),
        ca.jacobian(y, x),
        ca.jacobian(dy, x),
        ddy + gains[1] * dy + gains[0] * y,
    ]
    return ca.Function(f"orbit_terms_{domain}", [x, v, u, C, rng, gains, p], outs)


def compiled_orbit_terms(
    model: GeneratedModel, series_lengths: Mapping[str, int]
) -> dict[str, ca.Function]:
    """:func:`orbit_terms_function` of each domain ``{domain: K}``, compiled, cached by hash.

    The domains compile at once (``-O1``: the functions are large).
    """
    functions = [
        (f"orbit_terms_{d}", f"{d}:{K}", functools.partial(orbit_terms_function, model, d, K))
        for d, K in series_lengths.items()
    ]
    compiled = compiled_functions(model, functions, Path(__file__), flags=LARGE_FUNCTION_FLAGS)
    return dict(zip(series_lengths, compiled, strict=True))


def measurement_jacobian_function(model: GeneratedModel, measurement: Any) -> ca.Function:
    """SX ``x -> C_h = dh/dx`` ``(zeta, n_x)`` of a measurement model (built once)."""
    memo = (model.meta["hash"], "measurement", measurement.key())
    if memo not in _SX_FUNCTIONS:
        x = ca.SX.sym("x", model.n_x)
        C_h = ca.jacobian(measurement.expression(model, x), x)
        _SX_FUNCTIONS[memo] = ca.Function("measurement_jacobian", [x], [C_h])
    return _SX_FUNCTIONS[memo]


def passive_terms_function(model: GeneratedModel, domain: str) -> ca.Function:
    """SX ``(x) -> (f, F_x)`` of the unactuated model (built once)."""
    memo = (model.meta["hash"], "passive", domain)
    if memo not in _SX_FUNCTIONS:
        n = model.n_q
        x = ca.SX.sym("x", 2 * n)
        q, dq = x[:n], x[n:]
        Fm = model.casadi
        ddq = ca.solve(Fm[f"M_{domain}"](q), -Fm[f"h_{domain}"](q, dq, model.default_p))
        f = ca.vertcat(dq, ddq)
        _SX_FUNCTIONS[memo] = ca.Function(f"passive_terms_{domain}", [x], [f, ca.jacobian(f, x)])
    return _SX_FUNCTIONS[memo]


def node_terms(
    model: GeneratedModel, controller: Any, domain: str, measurement: Any, xs: Array
) -> dict[str, Array]:
    """The (H, L)-independent terms at orbit states ``xs`` ``(count, n_x)``.

    Returns arrays with a leading ``count``: ``f`` ``(n_x,)`` (closed-loop field, u = u*),
    ``F_x`` ``(n_x, n_x)``, ``F_u`` ``(n_x, n_u)``, ``G``, ``W``, ``Y``, ``Yd`` (module
    docstring), ``r`` ``(n_q,)`` and, with ``measurement``, ``C`` ``(zeta, n_x)``. ``u*``
    and ``ddq`` come from the controller's compiled closed loop (its reference xi; on
    the orbit they are the same for every xi). ``measurement`` may be ``None``.
    """
    count, nq, n = xs.shape[0], model.n_q, model.n_x
    if controller is None:
        outs = mapped_outputs(passive_terms_function(model, domain), [xs.T])
        terms = {"f": outs[0][..., 0], "F_x": outs[1]}
        if measurement is not None:
            terms["C"] = _measurement_jacobians(model, measurement, xs)
        return terms
    K = controller.curves[domain].coefficients.shape[1]
    loop = compiled_closed_loop(model, domain, K)
    args = controller.parameter_arguments(domain)
    dx, u = mapped_outputs(loop, [xs.T, *args])[:2]
    dx, u = dx[..., 0], u[..., 0]
    curve_args = args[1:]  # C, range, gains, p
    series_lengths = {d: c.coefficients.shape[1] for d, c in controller.curves.items()}
    M, R_x, N, B_x, Y, Yd, r = mapped_outputs(
        compiled_orbit_terms(model, series_lengths)[domain],
        [xs.T, dx[:, nq:].T, u.T, *curve_args],
    )
    Minv = np.linalg.solve(
        M, np.concatenate([np.broadcast_to(model.B, (count, *model.B.shape)), R_x], axis=2)
    )
    Minv_B, ddq_x = Minv[..., : model.n_u], Minv[..., model.n_u :]
    F_x = np.zeros((count, n, n))
    F_x[:, :nq, nq:] = np.eye(nq)
    F_x[:, nq:, :] = ddq_x
    F_u = np.zeros((count, n, model.n_u))
    F_u[:, nq:, :] = Minv_B
    k0, k1 = (float(g) for g in controller.gains)
    terms = {
        "f": dx,
        "F_x": F_x,
        "F_u": F_u,
        "G": N @ Minv_B,
        "W": B_x + N @ ddq_x + k1 * Yd + k0 * Y,
        "Y": Y,
        "Yd": Yd,
        "r": r[..., 0],
    }
    if measurement is not None:
        terms["C"] = _measurement_jacobians(model, measurement, xs)
    return terms


def _measurement_jacobians(model: GeneratedModel, measurement: Any, xs: Array) -> Array:
    return mapped_outputs(measurement_jacobian_function(model, measurement), [xs.T])[0]


def mapped_outputs(fn: ca.Function, args: list[Any]) -> list[Array]:
    """All outputs of ``fn`` at the columns of ``args[0]``, by one mapped call.

    Each output comes back as ``(count, rows, cols)``; the other arguments are shared.
    """
    count = np.asarray(args[0]).shape[1]
    outs = fn.map(count)(*args)
    outs = outs if isinstance(outs, (list, tuple)) else [outs]
    result = []
    for o in outs:
        a = np.asarray(o)
        result.append(a.reshape(a.shape[0], count, -1).transpose(1, 0, 2))
    return result


def closed_loop_field(model: GeneratedModel, controller: Any, domain: str) -> ca.Function:
    """MX ``x -> x'`` of the closed loop (compiled) or of the passive model."""
    x = ca.MX.sym("x", model.n_x)
    if controller is None:
        f = passive_terms_function(model, domain)(x)[0]
    else:
        K = controller.curves[domain].coefficients.shape[1]
        fn = compiled_closed_loop(model, domain, K, {"enable_fd": True})
        args = controller.parameter_arguments(domain)
        f = fn(x, *[ca.DM(a) for a in args])[0]
    return ca.Function(f"field_{domain}", [x], [f])
