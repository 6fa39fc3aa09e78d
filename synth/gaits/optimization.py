"""Periodic gait optimization by Hermite-Simpson direct collocation (CasADi + IPOPT).

One step of the first domain of a generated model plus its impact, closed by a symmetric
periodicity condition ``Delta(x(T)) = S_x x(0)`` (``S_x = blockdiag(S, S)``, ``S`` the
left/right mirror for ``biped3d``; the identity for ``fivelink``, whose impact already
swaps the legs), minimizing the cost of mechanical transport.

Formulation (separated Hermite-Simpson, ``N`` intervals, ``K = 2 N + 1`` points):

* decision variables at every point ``k``: the state ``x_k = (q_k, dq_k)``, the joint
  accelerations ``a_k`` (n_q), the torques ``u_k`` (n_u) and the positive / negative parts
  ``P+_k, P-_k >= 0`` of the actuator powers ``u_k * (B^T dq_k)``; plus the step time ``T``;
* dynamics in implicit form at every point, ``M(q_k) a_k + h(q_k, dq_k) - B u_k = 0`` (no
  inverse of ``M`` in the graph), and the Hermite-Simpson defects with
  ``f_k = (dq_k, a_k)``::

      x_(2i+1) = (x_2i + x_(2i+2)) / 2 + h / 8 (f_2i - f_(2i+2)),
      x_(2i+2) = x_2i + h / 6 (f_2i + 4 f_(2i+1) + f_(2i+2)),      h = T / N;

* the rigid impact in implicit form with the post-impact floating velocity ``dqe+``
  (n_qe) and the impulse ``Lambda`` (n_t) as variables: ``M_e (dqe+ - dqe-) = J^T Lambda``,
  ``J dqe+ = 0`` (the same equations as ``model.impact``; no linear solve in the graph,
  so the whole NLP expands to SX), then the domain's relabelling gives ``x+``;
* objective ``CMT = sum_k w_k sum_j (P+_jk + P-_jk) / (m g L)`` with Simpson weights
  ``w_k`` and ``P+ - P- = u * dq_act`` (an exact, smooth reformulation of ``|u dq|``: at
  the optimum one of the two parts vanishes), plus a small torque-squared regularization
  and a small torque-rate penalty (both weights in the options; they keep the torques
  from collapsing to spikes at the points where the joint rates vanish, which the
  quadrature would count as free); a first phase minimizes the mean squared torque from
  the built-in guess and warm-starts the CMT phase (one IPOPT solver, expanded to SX,
  exact Hessian; measured on biped3d with 40 intervals: ~3.5x less time per iteration
  than the unexpanded MX graph, and 159 iterations against 3,639 for limited-memory
  BFGS);
* constraints: the guard at touchdown ``s(x_2N) = 0``, ``sigma(x_2N) <= touchdown_rate``;
  swing-foot height above a clearance profile ``s_k >= c (4 t/T (1 - t/T))^2``; the ground
  reaction force ``F_z >= grf_margin m g`` and the friction cone ``|F_t| <= mu F_z``
  (``F_t = (F_x, F_y)`` in 3D, ``F_y`` in the plane) at every point; the impact impulse
  ``Lambda_z >= impulse_min`` inside the friction cone; lift-off of the old stance foot,
  ``sigma_next(x+) >= liftoff_rate``; periodicity ``x+ = S_x x_0``; average speed
  ``L / T = speed`` with ``L`` the swing-foot ``y`` at touchdown; the phasing variable
  strictly decreasing, ``dtau/dt <= -tau_rate`` (``tau`` is the virtual stance-leg angle
  from the +y axis: it starts above pi/2 with the hip behind the stance foot and
  decreases as the hip passes over it); torque bounds; joint ranges (knees flexed,
  ``qK <= 0`` with the models' sign convention); for 3D a lateral gap between the feet.

After IPOPT the gait is verified by re-integrating the open-loop dynamics (scipy
``solve_ivp``, DOP853, rtol 1e-10) under the collocation's own piecewise-quadratic torque
interpolant, and the periodicity error of the re-integrated step is reported.

Command line: ``python -m synth.gaits.optimization {fivelink,biped3d} [--intervals N]
[--hessian exact|limited-memory] [--out FILE]`` writes ``generated/<model>/gait.json``
and prints a summary; an unknown model gives one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from synth.gaits.gait import Gait, gait_path

__all__ = [
    "GaitSetup",
    "SETUPS",
    "initial_guess",
    "main",
    "optimize_gait",
    "verify_gait",
]

Array = np.ndarray

#: Friction coefficient of the friction-cone constraints: a design value below the
#: ground's 0.6 (``synth.gaits.orbit.FRICTION``), so that the exact closed-loop orbit, which
#: differs slightly from the optimized gait, stays inside the physical cone (the impulse
#: cone is active at the optimum).
MU = 0.5


@dataclass(frozen=True)
class GaitSetup:
    """Model-specific defaults of the gait optimization.

    Attributes:
        speed: Target average speed, m/s.
        step_time_bounds: Bounds on the step time ``T``, s.
        n_intervals: Number of collocation intervals.
        torque_limit: Bound on every joint torque, N m.
        q_bounds: Per coordinate name, ``(lower, upper)`` in rad.
        guess: Builds the hand-made initial guess ``(q0, qT, swing_knee, knee_bump,
            step_time)``: see :func:`initial_guess`.
        lateral_gap: 3D only: the swing foot stays at least this far on its own side
            of the stance foot (m, along x); ``None`` in the plane.
    """

    speed: float
    step_time_bounds: tuple[float, float]
    n_intervals: int
    torque_limit: float
    q_bounds: dict[str, tuple[float, float]]
    guess: Callable[[Any], tuple[Array, Array, int, float, float]]
    lateral_gap: float | None = None


def _guess_fivelink(model: Any) -> tuple[Array, Array, int, float, float]:
    """Legs symmetric about the vertical, torso leaning forward, knees flexed."""
    lean = -0.1  # torso pitch, rad (forward lean)
    half = 0.26  # half inter-leg angle, rad
    knee = -0.15
    # absolute femur angle = qT + qH
    q0 = np.array([lean, half - lean, knee, -half - lean, knee])
    qT = model.relabel["stance"] @ q0
    return q0, qT, model.coordinates.index("qK2"), -0.6, 0.55


def _guess_biped3d(model: Any) -> tuple[Array, Array, int, float, float]:
    """Right stance: right leg ahead at the start, mirror configuration at the end."""
    names = model.coordinates
    half = 0.22
    knee = -0.1
    q0 = np.zeros(model.n_q)
    q0[names.index("qRHS")] = half
    q0[names.index("qLHS")] = -half
    q0[names.index("qRK")] = knee
    q0[names.index("qLK")] = knee
    S = model.symmetry
    qT = S @ q0
    return q0, qT, names.index("qLK"), -0.6, 0.65


_KNEE = (-2.0, 0.0)

#: The built-in problems (models with a hand-made initial guess).
SETUPS: dict[str, GaitSetup] = {
    "fivelink": GaitSetup(
        speed=0.8,
        step_time_bounds=(0.25, 1.0),
        n_intervals=60,
        torque_limit=150.0,
        q_bounds={
            "qT": (-0.6, 0.4),
            "qH1": (-1.2, 1.2),
            "qH2": (-1.2, 1.2),
            "qK1": _KNEE,
            "qK2": _KNEE,
        },
        guess=_guess_fivelink,
    ),
    "biped3d": GaitSetup(
        speed=0.6,
        step_time_bounds=(0.3, 1.2),
        n_intervals=60,
        torque_limit=150.0,
        q_bounds={
            "qz": (-0.5, 0.5),
            "qy": (-0.5, 0.5),
            "qx": (-0.6, 0.4),
            "qRK": _KNEE,
            "qLK": _KNEE,
            "qRHS": (-1.2, 1.2),
            "qLHS": (-1.2, 1.2),
            "qRHF": (-0.5, 0.5),
            "qLHF": (-0.5, 0.5),
        },
        guess=_guess_biped3d,
        lateral_gap=0.05,
    ),
}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- model pieces
class _Pieces:
    """The CasADi functions of one domain that the transcription needs."""

    def __init__(self, model: Any, domain: str) -> None:
        F = model.casadi
        self.model = model
        self.domain = domain
        self.next = model.next_domain(domain)
        n_q, n_u = model.n_q, model.n_u
        dom = {d["name"]: d for d in model.meta["domains"]}[domain]
        self.swing_index = model.points_names.index(dom["swing"])
        self.planar = model.n_t == 2
        q = ca.SX.sym("q", n_q)
        dq = ca.SX.sym("dq", n_q)
        a = ca.SX.sym("a", n_q)
        u = ca.SX.sym("u", n_u)
        p = ca.SX.sym("p", 1)
        B = ca.DM(model.B)
        res = ca.mtimes(F[f"M_{domain}"](q), a) + F[f"h_{domain}"](q, dq, p) - ca.mtimes(B, u)
        grf = F[f"grf_{domain}"](q, dq, a, p)
        s, sigma = F[f"guard_{domain}"](q, dq)
        pos = F[f"points_{domain}"](q)[self.swing_index]
        tau = F[f"phase_{domain}"](q)
        dtau = ca.mtimes(ca.jacobian(tau, q), dq)
        power = u * ca.mtimes(B.T, dq)
        x = ca.vertcat(q, dq)
        self.point = ca.Function(
            "point",
            [x, a, u, p],
            [res, grf, s, sigma, pos, dtau, power],
            ["x", "a", "u", "p"],
            ["res", "grf", "s", "sigma", "pos", "dtau", "power"],
        )
        # implicit rigid impact: with dqe- = (-J_st[:, t] dq, dq) the floating velocity,
        # M_e (dqe+ - dqe-) - J_sw^T Lambda = 0 and J_sw dqe+ = 0 (the swing foot sticks)
        n_t, n_e = model.n_t, model.n_qe
        self.n_t, self.n_e = n_t, n_e
        xi = ca.SX.sym("x", 2 * n_q)
        dqe_p = ca.SX.sym("dqe_plus", n_e)
        lam = ca.SX.sym("impulse", n_t)
        qi, dqi = xi[:n_q], xi[n_q:]
        J_st = F[f"J_{dom['stance']}_e"](qi)
        J_sw = F[f"J_{dom['swing']}_e"](qi)
        dqe_m = ca.vertcat(-ca.mtimes(J_st[:, n_t:], dqi), dqi)
        Me = F["M_e"](qi)
        kkt = ca.vertcat(
            ca.mtimes(Me, dqe_p - dqe_m) - ca.mtimes(J_sw.T, lam), ca.mtimes(J_sw, dqe_p)
        )
        R = ca.DM(model.relabel[domain])
        x_plus = ca.vertcat(ca.mtimes(R, qi), ca.mtimes(R, dqe_p[n_t:]))
        self.impact = ca.Function(
            "impact_implicit",
            [xi, dqe_p, lam],
            [kkt, x_plus],
            ["x", "dqe_plus", "impulse"],
            ["kkt", "x_plus"],
        )
        qn = ca.SX.sym("q", n_q)
        dqn = ca.SX.sym("dq", n_q)
        _, sig_next = F[f"guard_{self.next}"](qn, dqn)
        self.sigma_next = ca.Function("sigma_next", [ca.vertcat(qn, dqn)], [sig_next])


# ---------------------------------------------------------------------- initial guess
def initial_guess(model: Any, n_intervals: int, setup: GaitSetup) -> dict[str, Array]:
    """The built-in deterministic guess: joints moving linearly between mirror poses.

    The coordinates go linearly from the start pose ``q0`` to the touchdown pose
    ``qT`` (with ``Delta``'s position part and ``S`` mapping one to the other), the swing
    knee flexes by a ``sin(pi t/T)`` bump for clearance; rates and accelerations are the
    exact derivatives of this path; torques are a least-squares fit of the dynamics.

    Returns:
        ``T`` (s), ``x`` ``(K, n_x)``, ``a`` ``(K, n_q)``, ``u`` ``(K, n_u)``.
    """
    q0, qT, knee, bump, T = setup.guess(model)
    K = 2 * n_intervals + 1
    t = np.linspace(0.0, T, K)
    s = t / T
    q = q0[None, :] + s[:, None] * (qT - q0)[None, :]
    dq = np.tile((qT - q0) / T, (K, 1))
    a = np.zeros((K, model.n_q))
    w = np.pi / T
    q[:, knee] += bump * np.sin(w * t)
    dq[:, knee] += bump * w * np.cos(w * t)
    a[:, knee] += -bump * w**2 * np.sin(w * t)
    x = np.hstack([q, dq])
    B = model.B
    domain = model.domains[0]
    u = np.zeros((K, model.n_u))
    for k in range(K):
        rhs = model.M(domain, q[k]) @ a[k] + model.h(domain, q[k], dq[k])
        u[k] = np.linalg.lstsq(B, rhs, rcond=None)[0]
    u = np.clip(u, -setup.torque_limit, setup.torque_limit)
    return {"T": np.array(T), "x": x, "a": a, "u": u}


def _impact_velocity(model: Any, domain: str, x: Array) -> tuple[Array, Array]:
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


# ---------------------------------------------------------------------- transcription
class _IterationPrinter(ca.Callback):
    """IPOPT iteration callback printing one line to stderr every ``every`` iterations."""

    def __init__(
        self, nx: int, ng: int, npar: int, lbg: Array, ubg: Array, every: int, label: str
    ) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.lbg, self.ubg = lbg, ubg
        self.every = every
        self.label = label
        self.iteration = 0
        self.start = time.perf_counter()
        self.construct("iteration_printer", {})

    def get_n_in(self) -> int:
        return int(ca.nlpsol_n_out())

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return str(ca.nlpsol_out(i))

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if n in ("p", "lam_p"):
            return ca.Sparsity.dense(self.npar)
        return ca.Sparsity(0, 0)

    def eval(self, arg: Sequence[Any]) -> list[Any]:
        if self.iteration % self.every == 0:
            g = np.asarray(arg[2]).ravel()
            viol = float(np.max(np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0)))
            f = float(np.asarray(arg[1]).ravel()[0])
            _log(
                f"  [{self.label}] iter {self.iteration:4d}  objective {f:.6e}  "
                f"constraint violation {viol:.2e}  {time.perf_counter() - self.start:6.1f} s"
            )
        self.iteration += 1
        return [0]


class _Transcription:
    """The Hermite-Simpson NLP of one step (built once, solved in phases)."""

    def __init__(
        self,
        model: Any,
        *,
        speed: float,
        step_time_bounds: tuple[float, float],
        n_intervals: int,
        setup: GaitSetup,
        mu: float,
        torque_limit: float,
        grf_margin: float,
        touchdown_rate: float,
        liftoff_rate: float,
        impulse_min: float,
        clearance: float,
        tau_rate: float,
        rate_limit: float,
        regularization: float,
        smoothing: float,
    ) -> None:
        self.model = model
        domain = model.domains[0]
        pc = _Pieces(model, domain)
        self.pieces = pc
        n_q, n_x, n_u = model.n_q, model.n_x, model.n_u
        N = n_intervals
        K = 2 * N + 1
        self.N, self.K = N, K
        self.speed = speed
        mg = model.total_mass * float(model.meta["gravity"])
        self.mg = mg
        # one-domain cycles (the impact relabels the legs): x+ = x0; two-domain cycles
        # (R -> L -> R): the next step is the mirror image, x+ = S_x x0
        one_domain = pc.next == domain
        if not one_domain and model.symmetry is None:
            raise ValueError(f"{model.name}: a two-domain gait needs the model's symmetry")
        S = np.eye(n_q) if one_domain else np.asarray(model.symmetry)
        self.S_x = np.kron(np.eye(2), S)
        p = ca.DM(model.default_p)

        # ---- variables (scaled): real = scale * z
        self.u_scale = 50.0
        self.a_scale = 10.0
        self.p_scale = 50.0
        self.i_scale = 10.0
        opti_vars: list[tuple[str, tuple[int, int]]] = [
            ("T", (1, 1)),
            ("x", (n_x, K)),
            ("a", (n_q, K)),
            ("u", (n_u, K)),
            ("pp", (n_u, K)),
            ("pm", (n_u, K)),
            ("dqe_plus", (pc.n_e, 1)),
            ("impulse", (pc.n_t, 1)),
        ]
        syms = {name: ca.MX.sym(name, *shape) for name, shape in opti_vars}
        self.var_names = [n for n, _ in opti_vars]
        self.var_shapes = dict(opti_vars)
        z = ca.vertcat(*[ca.vec(syms[n]) for n in self.var_names])
        self.z = z
        T = syms["T"]
        X = syms["x"]
        A = syms["a"] * self.a_scale
        U = syms["u"] * self.u_scale
        PP = syms["pp"] * self.p_scale
        PM = syms["pm"] * self.p_scale

        # ---- bounds on variables
        lb: dict[str, Array] = {}
        ub: dict[str, Array] = {}
        lb["T"], ub["T"] = np.array([[step_time_bounds[0]]]), np.array([[step_time_bounds[1]]])
        qlo = np.array([setup.q_bounds[c][0] for c in model.coordinates])
        qhi = np.array([setup.q_bounds[c][1] for c in model.coordinates])
        xlo = np.concatenate([qlo, -rate_limit * np.ones(n_q)])
        xhi = np.concatenate([qhi, rate_limit * np.ones(n_q)])
        lb["x"], ub["x"] = np.tile(xlo[:, None], (1, K)), np.tile(xhi[:, None], (1, K))
        lb["a"], ub["a"] = -np.inf * np.ones((n_q, K)), np.inf * np.ones((n_q, K))
        ulim = torque_limit / self.u_scale
        lb["u"], ub["u"] = -ulim * np.ones((n_u, K)), ulim * np.ones((n_u, K))
        for n in ("pp", "pm"):
            lb[n], ub[n] = np.zeros((n_u, K)), np.inf * np.ones((n_u, K))
        for n in ("dqe_plus", "impulse"):
            shape = self.var_shapes[n]
            lb[n], ub[n] = -np.inf * np.ones(shape), np.inf * np.ones(shape)
        self.lbz = np.concatenate([lb[n].ravel(order="F") for n in self.var_names])
        self.ubz = np.concatenate([ub[n].ravel(order="F") for n in self.var_names])

        # ---- point constraints (mapped over all K points)
        pmap = pc.point.map(K, "serial")
        res, grf, s, sigma, pos, dtau, power = pmap(X, A, U, ca.repmat(p, 1, K))
        g: list[ca.MX] = []
        lbg: list[Array] = []
        ubg: list[Array] = []
        names: list[tuple[str, int]] = []

        def add(name: str, expr: ca.MX, lo: Any, hi: Any) -> None:
            expr = ca.vec(expr)
            n = expr.shape[0]
            g.append(expr)
            lbg.append(np.broadcast_to(np.asarray(lo, dtype=float), (n,)).copy())
            ubg.append(np.broadcast_to(np.asarray(hi, dtype=float), (n,)).copy())
            names.append((name, n))

        add("dynamics", res / 10.0, 0.0, 0.0)
        # Hermite-Simpson defects
        h = T / N
        Fx = ca.vertcat(X[n_q:, :], A)
        x0, xm, x1 = X[:, 0:-1:2], X[:, 1::2], X[:, 2::2]
        f0, fm, f1 = Fx[:, 0:-1:2], Fx[:, 1::2], Fx[:, 2::2]
        add("hs_midpoint", xm - (x0 + x1) / 2 - h / 8 * (f0 - f1), 0.0, 0.0)
        add("hs_simpson", x1 - x0 - h / 6 * (f0 + 4 * fm + f1), 0.0, 0.0)
        add("power_split", (power - (PP - PM)) / self.p_scale, 0.0, 0.0)
        # ground reaction: unilateral and friction cone
        Fz = grf[2, :]
        add("grf_normal", Fz / mg, grf_margin, np.inf)
        if pc.planar:
            add("friction_plus", (mu * Fz - grf[1, :]) / mg, 0.0, np.inf)
            add("friction_minus", (mu * Fz + grf[1, :]) / mg, 0.0, np.inf)
        else:
            cone = (mu * Fz) ** 2 - grf[0, :] ** 2 - grf[1, :] ** 2
            add("friction_cone", cone / mg**2, 0.0, np.inf)
        # phasing variable strictly decreasing
        add("phase_rate", dtau, -np.inf, -tau_rate)
        # swing-foot clearance at interior points, guard at touchdown
        tk = np.linspace(0.0, 1.0, K)[1:-1]
        add("clearance", s[0, 1:-1], clearance * (4 * tk * (1 - tk)) ** 2, np.inf)
        add("touchdown_height", s[0, K - 1], 0.0, 0.0)
        add("touchdown_rate", sigma[0, K - 1], -np.inf, touchdown_rate)
        if setup.lateral_gap is not None and not pc.planar:
            # swing foot on its own side: the sign of x at the start (hip offset)
            side = np.sign(
                float(model.points(domain, np.zeros(n_q))[model.points_names[pc.swing_index]][0])
            )
            add("lateral_gap", side * pos[0, :], setup.lateral_gap, np.inf)
        # speed: step length / T
        length = pos[1, K - 1]
        add("speed", length - speed * T, 0.0, 0.0)
        # impact: periodicity, impulse, lift-off
        xT = X[:, K - 1]
        impulse = syms["impulse"] * self.i_scale
        kkt, x_plus = pc.impact(xT, syms["dqe_plus"], impulse)
        add("impact", kkt / self.i_scale, 0.0, 0.0)
        add("periodicity", x_plus - ca.mtimes(ca.DM(self.S_x), X[:, 0]), 0.0, 0.0)
        imp_n = impulse[impulse.shape[0] - 1]
        add("impulse_normal", imp_n, impulse_min, np.inf)
        if pc.planar:
            add(
                "impulse_friction",
                ca.vertcat(mu * imp_n - impulse[0], mu * imp_n + impulse[0]),
                0.0,
                np.inf,
            )
        else:
            add(
                "impulse_friction",
                (mu * imp_n) ** 2 - impulse[0] ** 2 - impulse[1] ** 2,
                0.0,
                np.inf,
            )
        add("liftoff", pc.sigma_next(x_plus), liftoff_rate, np.inf)

        self.g = ca.vertcat(*g)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.g_names = names

        # ---- objectives
        w = np.ones(K)
        w[1::2] = 4.0
        w[2:-1:2] = 2.0
        wdm = ca.DM(w / 6.0 / N).T  # times T gives Simpson weights
        work = T * ca.mtimes(wdm, ca.sum1(PP + PM).T)
        self.cmt_expr = work / (mg * speed * T)
        usq = T * ca.mtimes(wdm, ca.sum1((U / torque_limit) ** 2).T)
        self.effort_expr = usq / T
        dU = (U[:, 1:] - U[:, :-1]) / torque_limit
        self.smooth_expr = ca.sumsqr(dU) * (K - 1) / n_u
        self.obj_cmt = (
            self.cmt_expr + regularization * self.effort_expr + smoothing * self.smooth_expr
        )
        self.T_sym = T
        self.syms = syms

    # ------------------------------------------------------------------ packing
    def _scales(self) -> dict[str, float]:
        return {
            "T": 1.0,
            "x": 1.0,
            "a": self.a_scale,
            "u": self.u_scale,
            "pp": self.p_scale,
            "pm": self.p_scale,
            "dqe_plus": 1.0,
            "impulse": self.i_scale,
        }

    def pack(self, values: dict[str, Any]) -> Array:
        """Scaled decision vector from real values.

        ``values``: ``T`` (s), ``x`` ``(K, n_x)``, ``a`` ``(K, n_q)``, ``u``, ``pp``,
        ``pm`` ``(K, n_u)``, ``dqe_plus`` ``(n_qe,)``, ``impulse`` ``(n_t,)``.
        """
        scale = self._scales()
        parts = []
        for n in self.var_names:
            v = np.asarray(values[n], dtype=float)
            if v.ndim == 2:
                v = v.T  # (K, n) -> (n, K)
            parts.append(np.atleast_1d(v / scale[n]).ravel(order="F"))
        return np.concatenate(parts)

    def unpack(self, zval: Array) -> dict[str, Any]:
        """Real values (the layout of :meth:`pack`) from the scaled decision vector."""
        scale = self._scales()
        out: dict[str, Any] = {}
        i = 0
        for n in self.var_names:
            r, c = self.var_shapes[n]
            v = zval[i : i + r * c].reshape((r, c), order="F") * scale[n]
            i += r * c
            if n == "T":
                out[n] = float(v[0, 0])
            elif c == 1:
                out[n] = v[:, 0]
            else:
                out[n] = v.T
        return out

    def reset_power_split(self, zval: Array) -> Array:
        """Set ``P+, P-`` to the positive / negative parts of the powers of ``zval``."""
        v = self.unpack(zval)
        power = v["u"] * (v["x"][:, self.model.n_q :] @ self.model.B)
        v["pp"] = np.maximum(power, 0.0) + 1e-3
        v["pm"] = np.maximum(-power, 0.0) + 1e-3
        return self.pack(v)

    def build_solver(self, *, hessian: str, max_iter: int, tol: float, print_every: int) -> None:
        """Create the IPOPT solver (once) for the weighted objective of both phases.

        The objective is ``w_0 effort + w_1 (CMT + regularization)`` with the weights
        ``w`` an NLP parameter, so one expanded (SX) solver serves both phases.
        """
        self.weights = ca.MX.sym("w", 2)
        objective = self.weights[0] * self.effort_expr + self.weights[1] * self.obj_cmt
        self.printer = _IterationPrinter(
            self.z.shape[0], self.g.shape[0], 2, self.lbg, self.ubg, print_every, ""
        )
        opts: dict[str, Any] = {
            "expand": True,
            "ipopt.linear_solver": "mumps",
            "ipopt.tol": tol,
            "ipopt.constr_viol_tol": 1e-9,
            "ipopt.max_iter": max_iter,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.hessian_approximation": hessian,
            "ipopt.mu_strategy": "adaptive",
            "print_time": False,
            "iteration_callback": self.printer,
        }
        nlp = {"x": self.z, "p": self.weights, "f": objective, "g": self.g}
        self.solver = ca.nlpsol("gait", "ipopt", nlp, opts)

    def solve(
        self, z0: Array, weights: tuple[float, float], *, label: str
    ) -> tuple[Array, dict[str, Any]]:
        """Run IPOPT from ``z0`` with objective weights ``(effort, cmt)``."""
        self.printer.label = label
        self.printer.iteration = 0
        self.printer.start = time.perf_counter()
        start = time.perf_counter()
        sol = self.solver(
            x0=z0, p=list(weights), lbx=self.lbz, ubx=self.ubz, lbg=self.lbg, ubg=self.ubg
        )
        seconds = time.perf_counter() - start
        stats = self.solver.stats()
        zval = np.asarray(sol["x"]).ravel()
        gval = np.asarray(sol["g"]).ravel()
        viol = float(np.max(np.maximum(self.lbg - gval, 0) + np.maximum(gval - self.ubg, 0)))
        info = {
            "seconds": seconds,
            "iterations": int(stats["iter_count"]),
            "status": str(stats["return_status"]),
            "success": bool(stats["success"]),
            "objective": float(sol["f"]),
            "constraint_violation": viol,
        }
        _log(
            f"  [{label}] {info['status']}: {info['iterations']} iterations, "
            f"{seconds:.1f} s, objective {info['objective']:.6e}, violation {viol:.1e}"
        )
        return zval, info


def optimize_gait(
    model: Any,
    *,
    speed: float | None = None,
    step_time_bounds: tuple[float, float] | None = None,
    n_intervals: int | None = None,
    mu: float = MU,
    torque_limit: float | None = None,
    grf_margin: float = 0.05,
    touchdown_rate: float = -0.05,
    liftoff_rate: float = 0.01,
    impulse_min: float = 0.1,
    clearance: float = 0.02,
    tau_rate: float = 0.1,
    rate_limit: float = 15.0,
    regularization: float = 1e-2,
    smoothing: float = 1e-3,
    hessian: str = "exact",
    max_iter: int = 3000,
    tol: float = 1e-8,
    print_every: int = 10,
    verify: bool = True,
) -> Gait:
    """Optimize a period-one symmetric gait of ``model`` minimizing the CMT.

    Args:
        model: A generated model with a built-in setup (``fivelink`` or ``biped3d``).
        speed: Average speed ``L / T``, m/s (default: the model's setup).
        step_time_bounds: ``(T_min, T_max)``, s.
        n_intervals: Number ``N`` of Hermite-Simpson intervals.
        mu: Friction coefficient of the ground-reaction and impulse cones.
        torque_limit: ``|u_j| <=`` this, N m.
        grf_margin: Normal force ``F_z >= grf_margin * m g`` at every point.
        touchdown_rate: Swing-foot vertical velocity at touchdown ``sigma <=`` this, m/s.
        liftoff_rate: Vertical velocity of the old stance foot just after the impact
            ``>=`` this, m/s.
        impulse_min: Normal component of the impact impulse ``>=`` this, N s.
        clearance: Swing-foot height at mid-step ``>=`` this, m (profile
            ``clearance (4 s (1 - s))^2``, ``s = t / T``).
        tau_rate: ``dtau/dt <= -tau_rate``, rad/s (phasing variable decreasing).
        rate_limit: ``|dq_i| <=`` this, rad/s (sanity bound).
        regularization: Weight of the mean squared normalized torque ``mean((u /
            torque_limit)^2)`` added to the CMT (keeps the torques bounded away from
            bang-bang spikes that collocation can exploit).
        smoothing: Weight of ``sum_k |u_(k+1) - u_k|^2 / torque_limit^2 (K - 1) / n_u``,
            a mesh-independent approximation of ``T / torque_limit^2 int |du/dt|^2 dt /
            n_u``, added to the CMT (keeps the torque interpolant smooth, so that the
            re-integration matches the collocation).
        hessian: IPOPT ``hessian_approximation``: ``"exact"`` or ``"limited-memory"``.
        max_iter: IPOPT iteration limit per phase.
        tol: IPOPT tolerance.
        print_every: Print a progress line every this many iterations (stderr).
        verify: Re-integrate the optimized step (see :func:`verify_gait`).

    Returns:
        The gait; ``solver`` holds the seconds and iterations of both phases.

    Raises:
        ValueError: No built-in setup for the model, or IPOPT failed.
    """
    if model.name not in SETUPS:
        raise ValueError(
            f"no built-in gait setup for model {model.name!r} (have {', '.join(SETUPS)})"
        )
    setup = SETUPS[model.name]
    speed = setup.speed if speed is None else float(speed)
    step_time_bounds = setup.step_time_bounds if step_time_bounds is None else step_time_bounds
    n_intervals = setup.n_intervals if n_intervals is None else int(n_intervals)
    torque_limit = setup.torque_limit if torque_limit is None else float(torque_limit)
    options = {
        "speed": speed,
        "step_time_bounds": list(step_time_bounds),
        "n_intervals": n_intervals,
        "mu": mu,
        "torque_limit": torque_limit,
        "grf_margin": grf_margin,
        "touchdown_rate": touchdown_rate,
        "liftoff_rate": liftoff_rate,
        "impulse_min": impulse_min,
        "clearance": clearance,
        "tau_rate": tau_rate,
        "rate_limit": rate_limit,
        "regularization": regularization,
        "smoothing": smoothing,
        "lateral_gap": setup.lateral_gap,
        "q_bounds": {k: list(v) for k, v in setup.q_bounds.items()},
        "hessian": hessian,
    }
    t_total = time.perf_counter()
    _log(
        f"gait optimization of {model.name}: {n_intervals} Hermite-Simpson intervals, "
        f"speed {speed} m/s"
    )
    tr = _Transcription(
        model,
        speed=speed,
        step_time_bounds=step_time_bounds,
        n_intervals=n_intervals,
        setup=setup,
        mu=mu,
        torque_limit=torque_limit,
        grf_margin=grf_margin,
        touchdown_rate=touchdown_rate,
        liftoff_rate=liftoff_rate,
        impulse_min=impulse_min,
        clearance=clearance,
        tau_rate=tau_rate,
        rate_limit=rate_limit,
        regularization=regularization,
        smoothing=smoothing,
    )
    guess = initial_guess(model, n_intervals, setup)
    guess["pp"] = guess["pm"] = np.zeros_like(guess["u"])
    guess["dqe_plus"], guess["impulse"] = _impact_velocity(model, model.domains[0], guess["x"][-1])
    z0 = tr.reset_power_split(tr.pack(guess))
    _log(
        f"  NLP: {tr.z.shape[0]} variables, {tr.g.shape[0]} constraints "
        f"(built in {time.perf_counter() - t_total:.1f} s)"
    )
    t_build = time.perf_counter()
    tr.build_solver(hessian=hessian, max_iter=max_iter, tol=tol, print_every=print_every)
    build_seconds = time.perf_counter() - t_build
    _log(f"  IPOPT solver (expanded to SX, exact derivatives) built in {build_seconds:.1f} s")
    z1, info1 = tr.solve(z0, (1.0, 0.0), label="effort")
    z1 = tr.reset_power_split(z1)
    z2, info2 = tr.solve(z1, (0.0, 1.0), label="cmt")
    if not info2["success"]:
        raise ValueError(f"{model.name}: IPOPT did not converge ({info2['status']})")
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
    cycle = [model.domains[0]]
    while model.next_domain(cycle[-1]) != cycle[0]:
        cycle.append(model.next_domain(cycle[-1]))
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
        options=options,
        solver=solver_info,
    )
    if verify:
        gait.verification = verify_gait(model, gait)
    return gait


# ---------------------------------------------------------------------- verification
def verify_gait(
    model: Any, gait: Gait, *, rtol: float = 1e-10, atol: float = 1e-10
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
        the re-integration), rtol, atol.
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
    }


# ---------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m synth.gaits.optimization MODEL``: optimize, save, print a summary."""
    parser = argparse.ArgumentParser(
        prog="python -m synth.gaits.optimization", description="Optimize a periodic gait."
    )
    parser.add_argument("model", help=f"model name ({', '.join(SETUPS)})")
    parser.add_argument("--intervals", type=int, default=None, help="collocation intervals")
    parser.add_argument("--hessian", default="exact", choices=["exact", "limited-memory"])
    parser.add_argument("--out", type=Path, default=None, help="gait file (default: the package)")
    args = parser.parse_args(argv)
    if args.model not in SETUPS:
        print(
            f"synth.gaits.optimization: unknown model {args.model!r} (have {', '.join(SETUPS)})",
            file=sys.stderr,
        )
        return 2
    model = importlib.import_module(f"generated.{args.model}").model
    try:
        gait = optimize_gait(model, n_intervals=args.intervals, hessian=args.hessian)
    except ValueError as exc:
        print(f"synth.gaits.optimization: {exc}", file=sys.stderr)
        return 1
    out = args.out if args.out is not None else gait_path(model)
    gait.save(out)
    v = gait.verification
    print(f"{model.name}: wrote {out}")
    print(
        f"  step time {gait.step_time:.4f} s, step length {gait.step_length:.4f} m, "
        f"speed {gait.speed:.4f} m/s, CMT {gait.cmt:.4f}"
    )
    print(
        f"  IPOPT: {gait.solver['iterations']} iterations, {gait.solver['seconds']:.1f} s, "
        f"constraint violation {gait.solver['constraint_violation']:.1e}"
    )
    print(
        f"  re-integration (DOP853, rtol {v['rtol']:g}): periodicity error "
        f"{v['periodicity_error']:.2e}, node defect {v['node_defect_max']:.2e}, "
        f"CMT {v['cmt_integrated']:.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
