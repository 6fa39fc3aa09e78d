"""Symbolic derivation of the multi-domain hybrid model (SymPy, straight-line programs).

Kinematics run once, recursively from the base over the tree, in world-aligned
components with the base origin fixed: rotation ``R_i``, origin ``o_i``, angular
velocity ``w_i``, origin velocity ``v_i`` and the *bias* accelerations ``alpha_i``,
``a_i`` (those at zero joint acceleration). Dynamics follow from the projection
(Jourdain) form of Lagrange's equations,

    M = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i Jw_i,
    h = sum_i Jv_i^T m_i (a_ci - g) + Jw_i^T (I_i alpha_i + w_i x I_i w_i),

evaluated as one 3-vector dot product per (body, joint on its path) for ``h`` and per
(body, joint pair on its path) for ``M``; rotational terms of ``M`` use composite
(subtree) inertias. The
*extended* model adds the base translation; a *pinned* domain model measures positions
from its stance foot, whose Jacobian and bias acceleration are subtracted (``Jv - Jst``,
``a - a_st``), which is exact because the foot is held at rest. Nothing inverts M.

Symbols: ``q0..`` (rad), ``dq0..`` (rad/s), ``dqb0..`` (base velocity of the extended
model, m/s; ``h_e`` does not depend on it, by Galilean invariance), ``slope`` (rad).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import sympy
from sympy import Matrix

from modelgen.program import Program
from modelgen.spec import RobotSpec, axis_vector

__all__ = ["Derivation", "derive", "FUNCTION_SIGNATURES"]

#: Input names of every emitted function, by function kind.
FUNCTION_SIGNATURES: dict[str, tuple[str, ...]] = {
    "M_e": ("q",),
    "h_e": ("q", "dqe", "p"),
    "J_e": ("q",),
    "points_e": ("qe",),
    "body_rotations": ("q",),
    "body_euler": ("q",),
    "M": ("q",),
    "h": ("q", "dq", "p"),
    "points": ("q",),
    "J_swing": ("q",),
    "guard": ("q", "dq"),
    "com": ("q", "dq"),
    "energy": ("q", "dq", "p"),
    "grf": ("q", "dq", "ddq", "p"),
    "phase": ("q",),
    "phase_terms": ("q", "dq"),
}


@dataclass
class _Frame:
    """Kinematic state of a frame, world components, base origin at rest.

    ``alpha`` and ``a`` are the bias (zero joint acceleration) angular and linear
    accelerations of the frame origin; velocities enter through Jacobians instead.
    """

    R: Matrix
    o: Matrix
    w: Matrix
    alpha: Matrix
    a: Matrix
    joints: list[int] = field(default_factory=list)  # coordinate indices from the root


@dataclass(frozen=True)
class _MassBody:
    """A body with mass: its world-frame inertia, COM kinematics and Euler moment."""

    name: str
    m: sympy.Expr
    Iw: Matrix
    pc: Matrix
    ac: Matrix
    joints: list[int]
    N: Matrix


@dataclass(frozen=True)
class Derivation:
    """The recorded program and the expressions of every function to emit.

    ``functions`` maps a function name (e.g. ``"M_R"``) to its kind (a key of
    ``FUNCTION_SIGNATURES``) and its outputs ``[(name, Matrix)]``.
    """

    program: Program
    functions: dict[str, tuple[str, list[tuple[str, Matrix]]]]
    q: tuple[sympy.Symbol, ...]
    dq: tuple[sympy.Symbol, ...]
    ddq: tuple[sympy.Symbol, ...]
    qb: tuple[sympy.Symbol, ...]
    dqb: tuple[sympy.Symbol, ...]
    slope: sympy.Symbol


def _num(x: float) -> sympy.Rational:
    """A spec number as the exact rational of its shortest decimal form."""
    return sympy.Rational(repr(float(x)))


def _vec3(v: tuple[float, float, float]) -> Matrix:
    return Matrix([_num(c) for c in v])


def _cross(P: Program, a: Matrix, b: Matrix) -> Matrix:
    return P.vec(
        Matrix([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    )


def _dot(a: Matrix, b: Matrix) -> sympy.Expr:
    return sum((a[k] * b[k] for k in range(3)), sympy.Integer(0))


def _rot_axis(axis: Matrix, c: sympy.Expr, s: sympy.Expr) -> Matrix:
    """Rotation by an angle with cosine ``c`` and sine ``s`` about unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    K = Matrix([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return Matrix(sympy.eye(3) + s * K + (1 - c) * (K * K)).applyfunc(sympy.expand)


def _rpy(rpy: tuple[float, float, float]) -> Matrix:
    """URDF fixed rotation Rz(yaw) Ry(pitch) Rx(roll), evaluated exactly then rounded."""
    r, p, y = (sympy.Float(v, 30) for v in rpy)

    def rx(t: sympy.Expr) -> Matrix:
        return Matrix(
            [[1, 0, 0], [0, sympy.cos(t), -sympy.sin(t)], [0, sympy.sin(t), sympy.cos(t)]]
        )

    def ry(t: sympy.Expr) -> Matrix:
        return Matrix(
            [[sympy.cos(t), 0, sympy.sin(t)], [0, 1, 0], [-sympy.sin(t), 0, sympy.cos(t)]]
        )

    def rz(t: sympy.Expr) -> Matrix:
        return Matrix(
            [[sympy.cos(t), -sympy.sin(t), 0], [sympy.sin(t), sympy.cos(t), 0], [0, 0, 1]]
        )

    m = rz(y) * ry(p) * rx(r)
    return m.applyfunc(lambda e: _num(float(e)))


def derive(spec: RobotSpec, stage: Callable[[str], None] | None = None) -> Derivation:
    """Derive every function of the hybrid model of ``spec`` as one straight-line program.

    Args:
        spec: The validated robot description.
        stage: Called with ``"kinematics"``, ``"dynamics"``, ``"impact"`` as each part ends.
    """
    report = stage or (lambda _name: None)
    P = Program()
    n = spec.n_q
    index = {c: i for i, c in enumerate(spec.coordinates)}
    q = sympy.symbols(f"q0:{n}", real=True)
    dq = sympy.symbols(f"dq0:{n}", real=True)
    ddq = sympy.symbols(f"ddq0:{n}", real=True)
    nt = len(spec.translation_axes)
    qb = sympy.symbols(f"qb0:{nt}", real=True)
    dqb = sympy.symbols(f"dqb0:{nt}", real=True)
    slope = sympy.Symbol("slope", real=True)
    rows_t = ["xyz".index(a) for a in spec.translation_axes]  # world rows of the translation

    trig = {}
    for i in range(n):
        trig[i] = (P.let(sympy.cos(q[i])), P.let(sympy.sin(q[i])))

    zero = Matrix([0, 0, 0])
    axes_world: dict[int, Matrix] = {}
    joint_origin: dict[int, Matrix] = {}
    frames: dict[str, _Frame] = {}

    def child_frame(
        parent: _Frame, offset: Matrix, R_joint: Matrix, axis: Matrix, j: int
    ) -> _Frame:
        c, s = trig[j]
        r = P.vec(parent.R * offset)
        o = P.vec(parent.o + r)
        Rj = P.vec(R_joint)
        z = P.vec(Rj * axis)
        R = P.vec(Rj * _rot_axis(axis, c, s))
        wz = P.vec(z * dq[j])
        w = P.vec(parent.w + wz)
        u = _cross(P, parent.w, r)
        alpha = P.vec(parent.alpha + _cross(P, parent.w, wz))
        a = P.vec(parent.a + _cross(P, parent.alpha, r) + _cross(P, parent.w, u))
        axes_world[j] = z
        joint_origin[j] = o
        return _Frame(R, o, w, alpha, a, parent.joints + [j])

    # Base orientation: a chain of rotations about world-aligned axes at the base origin.
    frame = _Frame(sympy.eye(3), zero, zero, zero, zero, [])
    for rot in spec.base_rotations:
        frame = child_frame(frame, zero, frame.R, _vec3(axis_vector(rot.axis)), index[rot.name])
    frames[spec.base_body] = frame
    pending = list(spec.joints)
    while pending:  # joints in an order where each parent is known
        for jt in pending:
            if jt.parent in frames:
                parent = frames[jt.parent]
                R_joint = parent.R * _rpy(jt.rpy) if any(jt.rpy) else parent.R
                frames[jt.child] = child_frame(
                    parent, _vec3(jt.origin), R_joint, _vec3(jt.axis), index[jt.name]
                )
                pending.remove(jt)
                break

    report("kinematics")
    g = _num(spec.gravity)
    g_vec = P.vec(Matrix([0, g * sympy.sin(slope), -g * sympy.cos(slope)]))

    def point_kin(body: str, local: Matrix) -> tuple[Matrix, Matrix, list[int]]:
        """Position and bias acceleration of a body point, and the joints above it."""
        f = frames[body]
        r = P.vec(f.R * local)
        p = P.vec(f.o + r)
        a = P.vec(f.a + _cross(P, f.alpha, r) + _cross(P, f.w, _cross(P, f.w, r)))
        return p, a, f.joints

    def jac_column(j: int, p: Matrix) -> Matrix:
        return _cross(P, axes_world[j], P.vec(p - joint_origin[j]))

    # Per-body mass data in world components.
    bodies: list[_MassBody] = []
    for b in spec.bodies:
        f = frames[b.name]
        m = _num(b.mass)
        Ib = Matrix(3, 3, [_num(x) for row in b.inertia for x in row])
        if m == 0 and not any(Ib):
            continue  # massless link (e.g. between the two axes of a hip)
        Iw = P.vec(f.R * Ib * f.R.T) if any(Ib) else sympy.zeros(3, 3)
        pc, ac, joints = point_kin(b.name, _vec3(b.com))
        Iww = P.vec(Iw * f.w)
        N = P.vec(Iw * f.alpha + _cross(P, f.w, Iww))  # moment about the COM, N m
        bodies.append(_MassBody(b.name, m, Iw, pc, ac, joints, N))
    m_tot = sum((bd.m for bd in bodies), sympy.Integer(0))

    points = {pt.name: point_kin(pt.body, _vec3(pt.position)) for pt in spec.points}

    functions: dict[str, tuple[str, list[tuple[str, Matrix]]]] = {}

    def rotational_mass(M: Matrix) -> None:
        """Add sum_i Jw_i^T I_i Jw_i, using composite (subtree) rotational inertias."""
        for j in range(n):
            Ic = sympy.zeros(3, 3)
            for bd in bodies:
                if j in bd.joints:
                    Ic += bd.Iw
            if not any(Ic):
                continue
            Icz = P.vec(P.vec(Ic) * axes_world[j])
            for k in range(n):
                # Entry (k, j) for k an ancestor-or-self of j on the same path.
                for bd in bodies:
                    if j in bd.joints and k in bd.joints:
                        idx_j, idx_k = bd.joints.index(j), bd.joints.index(k)
                        if idx_k <= idx_j:
                            lo, hi = min(j, k), max(j, k)  # M is filled upper-triangular
                            M[lo, hi] += _dot(axes_world[k], Icz)
                        break

    def mass_and_bias(
        lin_jac: dict[str, dict[int, Matrix]], acc: dict[str, Matrix]
    ) -> tuple[Matrix, Matrix, Matrix]:
        """Joint-space M (n x n), h (n), and the total force sum m_i (a_i - g) (3)."""
        M = sympy.zeros(n, n)
        for bd in bodies:
            cols = lin_jac[bd.name]
            scaled = {j: P.vec(bd.m * c) for j, c in cols.items()}
            for j, cj in cols.items():
                for k, ck in scaled.items():
                    if k <= j:
                        M[k, j] += _dot(cj, ck)
        rotational_mass(M)
        for j in range(n):
            for k in range(j):
                M[j, k] = M[k, j]
        M = P.vec(M)
        h = sympy.zeros(n, 1)
        F_tot = zero
        for bd in bodies:
            F = P.vec(bd.m * (acc[bd.name] - g_vec))
            F_tot = F_tot + F
            for j, c in lin_jac[bd.name].items():
                h[j] += _dot(c, F)
            for j in bd.joints:
                h[j] += _dot(axes_world[j], bd.N)
        return M, h, P.vec(F_tot)

    # ---------------- extended (floating) model ----------------
    lin_e = {bd.name: {j: jac_column(j, bd.pc) for j in bd.joints} for bd in bodies}
    acc_e = {bd.name: bd.ac for bd in bodies}
    Mqq, hq, F_tot = mass_and_bias(lin_e, acc_e)
    ne = nt + n
    M_e = sympy.zeros(ne, ne)
    for a_ in range(nt):
        M_e[a_, a_] = m_tot
    Mtq = sympy.zeros(3, n)
    for bd in bodies:
        for j, c in lin_e[bd.name].items():
            Mtq[:, j] += bd.m * c
    Mtq = P.vec(Mtq)
    for a_, r in enumerate(rows_t):
        for j in range(n):
            M_e[a_, nt + j] = Mtq[r, j]
            M_e[nt + j, a_] = Mtq[r, j]
    M_e[nt:, nt:] = Mqq
    h_e = Matrix([F_tot[r] for r in rows_t] + list(hq))
    functions["M_e"] = ("M_e", [("M_e", M_e)])
    functions["h_e"] = ("h_e", [("h_e", h_e)])

    def point_jac(name: str) -> Matrix:
        """3 x n Jacobian of a point's position w.r.t. q (base fixed)."""
        p, _, joints = points[name]
        J = sympy.zeros(3, n)
        for j in joints:
            J[:, j] = jac_column(j, p)
        return J

    contacts = spec.contacts()
    for c in contacts:
        J = point_jac(c)
        Je = sympy.zeros(nt, ne)
        for a_, r in enumerate(rows_t):
            Je[a_, a_] = 1
            Je[a_, nt:] = J[r, :]
        functions[f"J_{c}_e"] = ("J_e", [("J", Je)])
    base_pos = sympy.zeros(3, 1)
    for a_, r in enumerate(rows_t):
        base_pos[r] = qb[a_]
    functions["points_e"] = (
        "points_e",
        [(name, Matrix(base_pos + points[name][0])) for name in (pt.name for pt in spec.points)],
    )
    functions["body_rotations"] = (
        "body_rotations",
        [(b.name, frames[b.name].R) for b in spec.bodies],
    )
    functions["body_euler"] = (
        "body_euler",
        [(b.name, _euler_zyx(P, frames[b.name].R)) for b in spec.bodies],
    )

    # ---------------- pinned model of each domain ----------------
    pinned = {}
    for dom in spec.domains:
        p_st, a_st, st_joints = points[dom.stance]
        lin_v = {}
        for bd in bodies:
            cols = {}
            for j in sorted(set(bd.joints) | set(st_joints)):
                # d(p_c - p_st)/dq_j as one cross product of a difference.
                pa = bd.pc if j in bd.joints else joint_origin[j]
                pb = p_st if j in st_joints else joint_origin[j]
                cols[j] = _cross(P, axes_world[j], P.vec(pa - pb))
            lin_v[bd.name] = cols
        acc_v = {bd.name: P.vec(bd.ac - a_st) for bd in bodies}
        M_v, h_v, _ = mass_and_bias(lin_v, acc_v)
        functions[f"M_{dom.name}"] = ("M", [("M", M_v)])
        functions[f"h_{dom.name}"] = ("h", [("h", P.vec(h_v))])
        pinned[dom.name] = (lin_v, acc_v, M_v)
    report("dynamics")

    # ---------------- contacts, guards, impacts, reaction forces ----------------
    for dom in spec.domains:
        d = dom.name
        p_st = points[dom.stance][0]
        lin_v, acc_v, M_v = pinned[d]
        J_st = point_jac(dom.stance)
        rel = {name: P.vec(points[name][0] - p_st) for name in (pt.name for pt in spec.points)}
        functions[f"points_{d}"] = ("points", list(rel.items()))
        J_sw = P.vec(point_jac(dom.swing) - J_st)
        functions[f"J_swing_{d}"] = ("J_swing", [("J", J_sw)])
        dq_vec = Matrix(dq)
        height = rel[dom.swing][2]
        functions[f"guard_{d}"] = (
            "guard",
            [("s", Matrix([height])), ("sigma", Matrix([_dot_row(J_sw, 2, dq_vec)]))],
        )
        Jc = sympy.zeros(3, n)
        pcom = zero
        acom = zero
        for bd in bodies:
            for j, c in lin_v[bd.name].items():
                Jc[:, j] += bd.m * c
            pcom = pcom + bd.m * (bd.pc - p_st)
            acom = acom + bd.m * acc_v[bd.name]
        Jc = P.vec(Jc / m_tot)
        pcom = P.vec(pcom / m_tot)
        vcom = P.vec(Jc * dq_vec)
        functions[f"com_{d}"] = ("com", [("p", pcom), ("v", vcom)])
        kinetic = sympy.Rational(1, 2) * (dq_vec.T * M_v * dq_vec)[0, 0]
        potential = -m_tot * _dot(g_vec, pcom)
        functions[f"energy_{d}"] = (
            "energy",
            [("T", Matrix([P.let(kinetic)])), ("V", Matrix([P.let(potential)]))],
        )
        # Ground reaction on the stance foot, from Newton's law for the whole robot (N).
        grf = P.vec(m_tot * (Jc * Matrix(ddq)) + P.vec(acom - m_tot * g_vec))
        functions[f"grf_{d}"] = ("grf", [("F", grf)])
        hip = rel[dom.hip]
        J_hip = P.vec(point_jac(dom.hip) - J_st)
        a_hip = P.vec(points[dom.hip][1] - points[dom.stance][1])
        if dom.phase_frame == "heading":
            hip, J_hip, a_hip = _heading_frame(P, spec, q, dq_vec, hip, J_hip, a_hip)
        tau = sympy.atan2(hip[2], hip[1])
        functions[f"phase_{d}"] = ("phase", [("tau", Matrix([tau]))])
        # Phasing variable terms for virtual constraints: tau, dtau/dq and the part of
        # d2tau/dt2 that does not depend on ddq (from the hip's bias acceleration).
        y, z = hip[1], hip[2]
        inv_r2 = P.let(1 / (y**2 + z**2))
        dtau = P.vec((y * J_hip[2, :] - z * J_hip[1, :]) * inv_r2)
        vy, vz = P.let(_dot_row(J_hip, 1, dq_vec)), P.let(_dot_row(J_hip, 2, dq_vec))
        tau_rate = P.let((y * vz - z * vy) * inv_r2)
        tau_bias = (y * a_hip[2] - z * a_hip[1]) * inv_r2 - 2 * tau_rate * (
            y * vy + z * vz
        ) * inv_r2
        functions[f"phase_terms_{d}"] = (
            "phase_terms",
            [("tau", Matrix([tau])), ("dtau", dtau), ("ddtau_bias", Matrix([P.let(tau_bias)]))],
        )
    report("impact")
    return Derivation(P, functions, q, dq, ddq, qb, dqb, slope)


def _heading_frame(
    P: Program,
    spec: RobotSpec,
    q: Any,
    dq: Matrix,
    h: Matrix,
    J: Matrix,
    a: Matrix,
) -> tuple[Matrix, Matrix, Matrix]:
    """The virtual leg ``h`` (3,), its Jacobian ``J`` (3, n) and bias ``a`` in the heading frame.

    With ``psi`` the base yaw and ``R = Rz(-psi)``: ``h' = R h``, ``J' = R J + R' h e_psi^T``
    and ``a' = R a + 2 R' (J dq) psi' + R'' h psi'^2`` (``R' = dR/dpsi``, ``R'' = -R`` on
    the x-y block), so that ``d2h'/dt2 = J' ddq + a'``. A rotation of the whole robot
    about the vertical through the stance foot changes ``psi`` and rotates ``h`` alike:
    ``h'`` and the phasing variable built from it do not depend on the yaw.
    """
    yaw = next(r.name for r in spec.base_rotations if r.axis == "z")
    k = spec.coordinates.index(yaw)
    c, s = P.let(sympy.cos(q[k])), P.let(sympy.sin(q[k]))
    R = Matrix([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    dR = Matrix([[-s, c, 0], [-c, -s, 0], [0, 0, 0]])
    v = P.vec(J * dq)
    rate = dq[k]
    e_k = Matrix([[1 if j == k else 0 for j in range(J.cols)]])
    h_new = P.vec(R * h)
    J_new = P.vec(R * J + (dR * h) * e_k)
    d2R_h = Matrix([-(R * h)[0], -(R * h)[1], 0])
    a_new = P.vec(R * a + 2 * rate * (dR * v) + rate**2 * d2R_h)
    return h_new, J_new, a_new


def _dot_row(J: Matrix, row: int, v: Matrix) -> sympy.Expr:
    return sum((J[row, k] * v[k] for k in range(J.cols)), sympy.Integer(0))


def _euler_zyx(P: Program, R: Matrix) -> Matrix:
    """(yaw, roll, pitch) with R = Rz(yaw) Ry(roll) Rx(pitch), as in the paper (rad)."""
    yaw = sympy.atan2(R[1, 0], R[0, 0])
    roll = sympy.atan2(-R[2, 0], sympy.sqrt(R[2, 1] ** 2 + R[2, 2] ** 2))
    pitch = sympy.atan2(R[2, 1], R[2, 2])
    return Matrix([yaw, roll, pitch])
