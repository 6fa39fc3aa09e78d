"""The Hermite-Simpson NLP of one gait step: variables, constraint groups, objective, IPOPT.

One step of the first domain of a generated model plus its impact, closed by the
periodicity condition ``Delta(x(T)) = S_x x(0)`` (``S_x`` the stride mirror), as one NLP.
:class:`Transcription` builds it once; the driver
(:func:`synth.gaits.optimization.optimize_gait`) solves it in phases by changing the
objective weights, an NLP parameter.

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
  the built-in guess and warm-starts the CMT phase (one IPOPT solver, expanded to SX
  with the exact Hessian: cheaper iterations than the unexpanded MX graph and far fewer
  than limited-memory BFGS; ``python -m bench.gait`` times it);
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

Every constraint belongs to a named group. When IPOPT fails, :meth:`Transcription.diagnosis`
names the most violated group, the inequality groups held at their bound and the option
that relaxes each (:data:`RELAXED_BY`), and the variable bounds that are active
(:data:`BOUND_OPTIONS`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from modelgen.runtime import GeneratedModel
from synth.cycle import stride_mirror
from synth.gaits.options import GaitOptions
from synth.threads import blas_limited

__all__ = ["BINDING_NAMED", "BOUND_OPTIONS", "RELAXED_BY", "Transcription"]

Array = np.ndarray


#: The option that relaxes each constraint group (named in a failure's diagnosis).
RELAXED_BY: dict[str, str] = {
    "clearance": "clearance or scuff_window",
    "grf_normal": "grf_margin",
    "friction_plus": "mu",
    "friction_minus": "mu",
    "friction_cone": "mu",
    "impulse_friction": "mu",
    "impulse_normal": "impulse_min",
    "phase_rate": "tau_rate",
    "touchdown_rate": "touchdown_rate",
    "liftoff": "liftoff_rate",
    "lateral_gap": "lateral_gap",
    "speed": "speed or step_time_bounds",
}
#: How many binding constraint groups a failure names (those bound at most points first).
BINDING_NAMED = 2
#: Variable bounds and the options that set them.
BOUND_OPTIONS: dict[str, str] = {
    "T": "step_time_bounds",
    "q": "q_bounds",
    "dq": "rate_limit",
    "u": "torque_limit",
}


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- model pieces
class _Pieces:
    """The CasADi functions of one domain that the transcription needs."""

    def __init__(self, model: GeneratedModel, domain: str) -> None:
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


class Transcription:
    """The Hermite-Simpson NLP of one step (built once, solved in phases)."""

    def __init__(self, model: GeneratedModel, options: GaitOptions) -> None:
        o = options
        speed, n_intervals, mu, torque_limit = o.speed, o.n_intervals, o.mu, o.torque_limit
        step_time_bounds, rate_limit = o.step_time_bounds, o.rate_limit
        grf_margin, tau_rate, clearance = o.grf_margin, o.tau_rate, o.clearance
        touchdown_rate, liftoff_rate, impulse_min = o.touchdown_rate, o.liftoff_rate, o.impulse_min
        regularization, smoothing = o.regularization, o.smoothing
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
        self.S_x = stride_mirror(model, domain)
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
        qlo, qhi = o.bounds(model.coordinates)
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
        tk = np.linspace(0.0, 1.0, K)
        inside = np.arange(1, K - 1)
        if o.scuff_window is not None:  # kneeless: the foot may pass the ground there
            s0, s1 = o.scuff_window
            inside = inside[(tk[inside] <= s0) | (tk[inside] >= s1)]
        tc = tk[inside]
        add("clearance", s[0, inside.tolist()], clearance * (4 * tc * (1 - tc)) ** 2, np.inf)
        add("touchdown_height", s[0, K - 1], 0.0, 0.0)
        add("touchdown_rate", sigma[0, K - 1], -np.inf, touchdown_rate)
        if o.lateral_gap is not None and not pc.planar:
            # swing foot on its own side: the sign of x at the start (hip offset)
            side = np.sign(
                float(model.points(domain, np.zeros(n_q))[model.points_names[pc.swing_index]][0])
            )
            add("lateral_gap", side * pos[0, :], o.lateral_gap, np.inf)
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

    def diagnosis(self, zval: Array, gval: Array) -> str:
        """Which constraints hold the problem: the most violated, the binding options.

        ``gval`` ``(n_g,)``: the constraint values at ``zval`` (scaled as the NLP states
        them). An infeasible problem spreads its violation over the equality constraints
        (dynamics) to satisfy the inequalities, so besides the most violated group this
        names the inequality groups held at their bound and the option relaxing each,
        and the variable bounds that are active. Returns e.g. ``"most violated:
        hs_simpson (8.5e-02); binding: clearance (relax clearance or scuff_window);
        at their bounds: u (torque_limit)"``.
        """
        excess = np.maximum(self.lbg - gval, 0) + np.maximum(gval - self.ubg, 0)
        worst, where = 0.0, ""
        binding: dict[str, float] = {}  # group -> fraction of its constraints at the bound
        offset = 0
        for name, n in self.g_names:
            part = slice(offset, offset + n)
            offset += n
            value = float(np.max(excess[part], initial=0.0))
            if value > worst:
                worst, where = value, name
            lo, hi, g = self.lbg[part], self.ubg[part], gval[part]
            at_bound = (np.isfinite(lo) & (g <= lo + 1e-6)) | (np.isfinite(hi) & (g >= hi - 1e-6))
            if name in RELAXED_BY and np.any(lo != hi) and np.any(at_bound):
                binding[name] = max(binding.get(name, 0.0), float(np.mean(at_bound)))
        parts = []
        if where:
            relax = RELAXED_BY.get(where, "n_intervals, step_time_bounds or q_bounds")
            parts.append(f"most violated: {where} ({worst:.1e}; relax {relax})")
        if binding:  # the groups held at their bound at the most of their points
            ranked = sorted(binding, key=lambda n: -binding[n])[:BINDING_NAMED]
            parts.append("binding: " + ", ".join(f"{n} (relax {RELAXED_BY[n]})" for n in ranked))
        v = self.unpack(zval)
        low_z, high_z = self.unpack(self.lbz), self.unpack(self.ubz)
        n_q = self.model.n_q
        slices = {
            "T": (v["T"], low_z["T"], high_z["T"]),
            "q": (v["x"][:, :n_q], low_z["x"][:, :n_q], high_z["x"][:, :n_q]),
            "dq": (v["x"][:, n_q:], low_z["x"][:, n_q:], high_z["x"][:, n_q:]),
            "u": (v["u"], low_z["u"], high_z["u"]),
        }
        active = []
        for name, (val, low, high) in slices.items():
            width = np.maximum(np.abs(high - low), 1.0)
            if np.any(np.abs(val - low) <= 1e-6 * width) or np.any(
                np.abs(high - val) <= 1e-6 * width
            ):
                active.append(f"{name} ({BOUND_OPTIONS[name]})")
        if active:
            parts.append("at their bounds: " + ", ".join(active))
        return "; ".join(parts) if parts else "no constraint violated"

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
        with blas_limited(1):  # MUMPS's result must not depend on the core count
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
            "diagnosis": self.diagnosis(zval, gval),
        }
        _log(
            f"  [{label}] {info['status']}: {info['iterations']} iterations, "
            f"{seconds:.1f} s, objective {info['objective']:.6e}, violation {viol:.1e}"
        )
        return zval, info
