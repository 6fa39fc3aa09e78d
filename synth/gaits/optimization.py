"""Periodic gait optimization by Hermite-Simpson direct collocation (CasADi + IPOPT).

One step of the first domain of a generated model plus its impact, closed by a symmetric
periodicity condition ``Delta(x(T)) = S_x x(0)`` (``S_x = blockdiag(S, S)``, ``S`` the
left/right mirror for ``biped3d``; the identity for ``fivelink``, whose impact already
swaps the legs), minimizing the cost of mechanical transport.

The NLP (variables, constraint groups, objective, the IPOPT solver) is
:class:`synth.gaits.transcription.Transcription`, built once. This module drives it:
the deterministic initial guess (joints moving linearly between a start pose from the
leg geometry and the end pose that closes the impact), a first phase that minimizes the
mean squared torque from that guess, warm-starting the CMT phase (both on the same
solver, the weights an NLP parameter), and a one-line :class:`GaitNotConverged` naming
the constraint group at fault when IPOPT fails.

After IPOPT the gait is verified by re-integrating the open-loop dynamics (scipy
``solve_ivp``, DOP853, rtol 1e-10) under the collocation's own piecewise-quadratic torque
interpolant, and the periodicity error of the re-integrated step is reported.

Settings: one :class:`synth.gaits.options.GaitOptions` (read from the model's options
file, see :mod:`synth.gaits.options`). Command line: ``synth gait MODEL|SPEC`` (:mod:`synth.cli`)
writes ``gait.json`` into the model's package folder.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from modelgen.runtime import GeneratedModel
from synth.cycle import domain_cycle, stride_mirror
from synth.errors import SynthError
from synth.gaits.gait import Gait
from synth.gaits.options import (
    GUESS_STEP_LENGTH,
    GaitOptions,
    GaitOptionsError,
    leg_length,
    options_for,
)
from synth.gaits.transcription import Transcription

__all__ = [
    "GaitNotConverged",
    "initial_guess",
    "guess_start_pose",
    "optimize_gait",
    "verify_gait",
]

Array = np.ndarray


class GaitNotConverged(SynthError, ValueError):
    """IPOPT did not converge to a gait (one line naming the model and the status)."""


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- initial guess
def _end_pose_map(model: GeneratedModel, domain: str) -> Array:
    """``E`` with ``q(T) = E q(0)`` on a periodic gait: ``R^-1 S`` (``S = I``, one domain)."""
    S = stride_mirror(model, domain)[: model.n_q, : model.n_q]
    return np.asarray(np.linalg.solve(model.relabel[domain], S))


def guess_start_pose(model: GeneratedModel, step_length: float) -> Array:
    """Post-impact pose from the leg geometry, nearest ``q = 0`` (least squares).

    The swing foot is on the ground ``step_length`` (m) behind the stance foot.
    Gauss-Newton on the two conditions (swing height 0, swing ``y = -step_length``) with
    minimum-norm steps from ``q = 0``; the Jacobian by central differences.
    """
    domain = model.domains[0]
    swing = {d["name"]: d for d in model.meta["domains"]}[domain]["swing"]

    def residual(q: Array) -> Array:
        p = model.points(domain, q)[swing]
        return np.array([p[2], p[1] + step_length])

    q = np.zeros(model.n_q)
    for _ in range(50):
        r = residual(q)
        if np.max(np.abs(r)) < 1e-12:
            break
        J = np.empty((2, model.n_q))
        for j in range(model.n_q):
            e = np.zeros(model.n_q)
            e[j] = 1e-7
            J[:, j] = (residual(q + e) - residual(q - e)) / 2e-7
        # minimum-norm solution of the linearized conditions: q_new = J^+ (J q - r)
        q = np.linalg.lstsq(J, J @ q - r, rcond=None)[0]
    return q


def initial_guess(model: GeneratedModel, options: GaitOptions) -> dict[str, Array]:
    """The deterministic guess: joints moving linearly between the start and end poses.

    The coordinates go linearly from the start pose ``q0`` (``options.guess.start``, or
    :func:`guess_start_pose`) to the touchdown pose ``qT = R^-1 S q0`` (so that the
    impact's position part closes the step), the ``bump_joint`` moves by a
    ``bump * sin(pi t/T)`` excursion; rates and accelerations are the exact derivatives
    of this path; torques are a least-squares fit of the dynamics.

    Returns:
        ``T`` (s), ``x`` ``(K, n_x)``, ``a`` ``(K, n_q)``, ``u`` ``(K, n_u)``.
    """
    g = options.guess
    domain = model.domains[0]
    lo, hi = options.step_time_bounds
    if g.step_time is not None:
        T = g.step_time
    else:
        T = float(np.clip(GUESS_STEP_LENGTH * leg_length(model) / options.speed, lo, hi))
    if g.start is not None:
        q0 = np.zeros(model.n_q)
        for name, value in g.start:
            q0[model.coordinates.index(name)] = value
    else:
        q0 = guess_start_pose(model, options.speed * T)
    qT = _end_pose_map(model, domain) @ q0
    K = 2 * options.n_intervals + 1
    t = np.linspace(0.0, T, K)
    s = t / T
    q = q0[None, :] + s[:, None] * (qT - q0)[None, :]
    dq = np.tile((qT - q0) / T, (K, 1))
    a = np.zeros((K, model.n_q))
    if g.bump_joint is not None:
        knee = model.coordinates.index(g.bump_joint)
        w = np.pi / T
        q[:, knee] += g.bump * np.sin(w * t)
        dq[:, knee] += g.bump * w * np.cos(w * t)
        a[:, knee] += -g.bump * w**2 * np.sin(w * t)
    x = np.hstack([q, dq])
    B = model.B
    u = np.zeros((K, model.n_u))
    for k in range(K):
        rhs = model.M(domain, q[k]) @ a[k] + model.h(domain, q[k], dq[k])
        u[k] = np.linalg.lstsq(B, rhs, rcond=None)[0]
    u = np.clip(u, -options.torque_limit, options.torque_limit)
    return {"T": np.array(T), "x": x, "a": a, "u": u}


def _impact_velocity(model: GeneratedModel, domain: str, x: Array) -> tuple[Array, Array]:
    """Post-impact floating velocity ``dqe+`` ``(n_qe,)`` and impulse ``(n_t,)`` (numpy)."""
    d = {e["name"]: e for e in model.meta["domains"]}[domain]
    q, dq = x[: model.n_q], x[model.n_q :]
    nt, ne = model.n_t, model.n_qe
    dqe = np.concatenate([model.base_velocity(domain, q, dq), dq])
    Me = model.M_e(q)
    J = model.J_e(d["swing"], q)
    kkt = np.zeros((ne + nt, ne + nt))
    kkt[:ne, :ne] = Me
    kkt[:ne, ne:] = -J.T
    kkt[ne:, :ne] = J
    sol = np.linalg.solve(kkt, np.concatenate([Me @ dqe, np.zeros(nt)]))
    return sol[:ne], sol[ne:]


def _not_converged(model: GeneratedModel, options: GaitOptions, info: dict[str, Any]) -> Exception:
    return GaitNotConverged(
        f"{model.name}: IPOPT did not converge ({info['status']}, {info['iterations']} "
        f"iterations, constraint violation {info['constraint_violation']:.1e}; "
        f"{info['diagnosis']}; options {options.source})"
    )


def optimize_gait(
    model: GeneratedModel,
    options: GaitOptions | None = None,
    *,
    print_every: int = 10,
    verify: bool = True,
    **changes: Any,
) -> Gait:
    """Optimize a period-one symmetric gait of ``model`` minimizing the CMT.

    Args:
        model: A generated model with actuators (``modelgen.runtime.GeneratedModel``).
        options: The settings (:class:`~synth.gaits.options.GaitOptions`); default
            :func:`~synth.gaits.options.options_for` the model (its built-in file, else
            defaults derived from the model).
        print_every: Print a progress line every this many iterations (stderr).
        verify: Re-integrate the optimized step (see :func:`verify_gait`).
        **changes: Fields of ``options`` to replace, e.g. ``speed=0.7`` or
            ``n_intervals=20`` (``None`` values are ignored).

    Returns:
        The gait; ``solver`` holds the seconds and iterations of both phases.

    Raises:
        GaitOptionsError: An option does not fit the model (one line).
        GaitNotConverged: IPOPT did not converge (one line naming the model).
    """
    if model.n_u == 0:
        raise GaitOptionsError(
            str(model.package_dir), "model", f"{model.name} has no actuators: no gait to optimize"
        )
    options = (options if options is not None else options_for(model)).replace(**changes)
    options.check_model(model)
    n_intervals, speed = options.n_intervals, options.speed
    t_total = time.perf_counter()
    _log(
        f"gait optimization of {model.name}: {n_intervals} Hermite-Simpson intervals, "
        f"speed {speed} m/s"
    )
    tr = Transcription(model, options)
    guess = initial_guess(model, options)
    guess["pp"] = guess["pm"] = np.zeros_like(guess["u"])
    guess["dqe_plus"], guess["impulse"] = _impact_velocity(model, model.domains[0], guess["x"][-1])
    z0 = tr.reset_power_split(tr.pack(guess))
    _log(
        f"  NLP: {tr.z.shape[0]} variables, {tr.g.shape[0]} constraints "
        f"(built in {time.perf_counter() - t_total:.1f} s)"
    )
    t_build = time.perf_counter()
    tr.build_solver(
        hessian=options.hessian,
        max_iter=options.max_iter,
        tol=options.tol,
        print_every=print_every,
    )
    build_seconds = time.perf_counter() - t_build
    _log(f"  IPOPT solver (expanded to SX, exact derivatives) built in {build_seconds:.1f} s")
    z1, info1 = tr.solve(z0, (1.0, 0.0), label="effort")
    if not info1["success"] and info1["status"] == "Infeasible_Problem_Detected":
        raise _not_converged(model, options, info1)
    z1 = tr.reset_power_split(z1)
    z2, info2 = tr.solve(z1, (0.0, 1.0), label="cmt")
    if not info2["success"]:
        raise _not_converged(model, options, info2)
    sol = tr.unpack(z2)
    T = float(sol["T"])
    K = tr.K
    t = np.linspace(0.0, T, K)
    x, u = sol["x"], sol["u"]
    pts = model.points(model.domains[0], x[-1, : model.n_q])
    length = float(pts[model.points_names[tr.pieces.swing_index]][1])
    parts = ca.Function("parts", [tr.z], [tr.cmt_expr, tr.effort_expr, tr.smooth_expr])(z2)
    cmt, effort, smooth = (float(v) for v in parts)
    seconds = time.perf_counter() - t_total
    solver_info = {
        "seconds": seconds,
        "build_seconds": build_seconds,
        "iterations": info1["iterations"] + info2["iterations"],
        "constraint_violation": info2["constraint_violation"],
        "status": info2["status"],
        "phases": [dict(info1, name="effort"), dict(info2, name="cmt")],
        "objective_terms": {"cmt": cmt, "effort": effort, "smoothing": smooth},
        "n_variables": int(tr.z.shape[0]),
        "n_constraints": int(tr.g.shape[0]),
    }
    cycle = domain_cycle(model, model.domains[0])
    gait = Gait(
        model=model.name,
        model_hash=model.meta["hash"],
        domains=cycle,
        t=t,
        x=x,
        u=u,
        step_time=T,
        step_length=length,
        speed=length / T,
        cmt=cmt,
        symmetry=tr.S_x,
        options=options.to_dict(),
        solver=solver_info,
    )
    if verify:
        gait.verification = verify_gait(model, gait)
    return gait


# ---------------------------------------------------------------------- verification
def verify_gait(
    model: GeneratedModel, gait: Gait, *, rtol: float = 1e-10, atol: float = 1e-10
) -> dict[str, Any]:
    """Re-integrate the open-loop step and measure how periodic it is.

    Integrates ``dx = f(x) + g(x) u(t)`` of the first domain with DOP853 from ``x(0)``
    under the Hermite-Simpson torque interpolant :meth:`Gait.u_at`, over ``[0, T]``, and
    also interval by interval from each collocation node.

    Returns:
        ``periodicity_error`` (max abs of ``Delta(x_sim(T)) - S_x x(0)``), ``final_state_error``
        (max abs of ``x_sim(T) - x(T)``), ``node_defect_max`` (max abs over intervals of the
        re-integrated node-to-node state minus the next node), ``touchdown_height`` (swing
        height of the re-integrated ``x_sim(T)``, m), ``cmt_integrated`` (CMT integrated along
        the re-integration), ``cmt_piecewise`` (CMT integrated interval by interval from
        each node: the check of the collocation's quadrature, free of the open-loop drift
        that ``cmt_integrated`` also holds), rtol, atol.
    """
    domain = gait.domains[0]
    n_q = model.n_q
    B = model.B
    mg = model.total_mass * float(model.meta["gravity"])

    def rhs(t: float, y: Array) -> Array:
        x = y[:-1]
        u = gait.u_at(t)
        dx = model.dynamics(domain, x, u)
        return np.concatenate([dx, [np.sum(np.abs(u * (B.T @ x[n_q:])))]])

    y0 = np.concatenate([gait.x0, [0.0]])
    sol = solve_ivp(rhs, (0.0, gait.step_time), y0, method="DOP853", rtol=rtol, atol=atol)
    xT = sol.y[:-1, -1]
    work = float(sol.y[-1, -1])
    x_plus, _ = model.impact(domain, xT)
    period_err = float(np.max(np.abs(x_plus - gait.symmetry @ gait.x0)))
    defects = []
    work_piecewise = 0.0
    for i in range(gait.n_intervals):
        t0, t1 = gait.t[2 * i], gait.t[2 * i + 2]
        si = solve_ivp(
            rhs,
            (t0, t1),
            np.concatenate([gait.x[2 * i], [0.0]]),
            method="DOP853",
            rtol=rtol,
            atol=atol,
        )
        defects.append(float(np.max(np.abs(si.y[:-1, -1] - gait.x[2 * i + 2]))))
        work_piecewise += float(si.y[-1, -1])
    s, _ = model.guard(domain, xT)
    return {
        "method": "DOP853",
        "rtol": rtol,
        "atol": atol,
        "periodicity_error": period_err,
        "final_state_error": float(np.max(np.abs(xT - gait.xT))),
        "node_defect_max": max(defects),
        "touchdown_height": float(s),
        "cmt_integrated": work / (mg * gait.step_length),
        "cmt_piecewise": work_piecewise / (mg * gait.step_length),
    }
