"""Physics checks of the generated models against independent computations."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from modelgen.errors import ModelgenError, ShapeError, UnknownDomain
from modelgen.runtime import GeneratedModel
from modelgen.spec import RobotSpec
from modelgen.urdf_export import EXTENDED_BASE_JOINTS, export_urdf
from tests.conftest import random_states
from tests.tolerances import (
    ENERGY_DRIFT_REL,
    FD2_TOL,
    FD_RTOL,
    FD_STEP,
    IMPACT_FOOT_VELOCITY_ATOL,
    IMPACT_MOMENTUM_RTOL,
    INTEGRATOR_TOL,
    PINOCCHIO_ATOL,
    PINOCCHIO_RTOL,
    SYMMETRY_ATOL,
)

N_STATES = 20


def test_pinned_mass_matrix_symmetric_positive_definite(model: GeneratedModel) -> None:
    for domain in model.domains:
        for q, _ in random_states(model.n_q, N_STATES):
            M = model.M(domain, q)
            assert_allclose(M, M.T, rtol=0, atol=SYMMETRY_ATOL)
            assert np.linalg.eigvalsh(M).min() > 0, f"{domain}: M not positive definite at {q}"


def _pinocchio(spec: RobotSpec) -> tuple[pin.Model, pin.Data, list[int]]:
    pmodel = pin.buildModelFromXML(export_urdf(spec))
    pmodel.gravity.linear = np.array([0.0, 0.0, -spec.gravity])
    ours = list(EXTENDED_BASE_JOINTS[spec.dimension]) + list(spec.coordinates)
    names = list(pmodel.names)
    # Every joint is 1-DOF, so joint k (k >= 1) has q index idx_q = k - 1 ... read it.
    perm = [pmodel.joints[names.index(o)].idx_q for o in ours]
    return pmodel, pmodel.createData(), perm


def test_extended_model_matches_pinocchio(model: GeneratedModel, spec: RobotSpec) -> None:
    """M_e and h_e equal Pinocchio's CRBA and nonLinearEffects on the exported URDF."""
    pmodel, data, perm = _pinocchio(spec)
    assert pmodel.nq == model.n_qe
    flat = np.zeros(1)  # Pinocchio's gravity is the slope-0 one
    rng = np.random.default_rng(7)
    for q, dq in random_states(model.n_q, N_STATES):
        base = rng.uniform(-1, 1, model.n_t)
        dbase = rng.uniform(-1, 1, model.n_t)
        qe = np.concatenate([base, q])
        dqe = np.concatenate([dbase, dq])
        qp = np.zeros(pmodel.nq)
        vp = np.zeros(pmodel.nv)
        qp[perm] = qe
        vp[perm] = dqe
        Mp = pin.crba(pmodel, data, qp)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T  # crba fills the upper triangle
        hp = pin.nonLinearEffects(pmodel, data, qp, vp)
        assert_allclose(
            model.M_e(q), Mp[np.ix_(perm, perm)], rtol=PINOCCHIO_RTOL, atol=PINOCCHIO_ATOL
        )
        assert_allclose(model.h_e(q, dqe, flat), hp[perm], rtol=PINOCCHIO_RTOL, atol=PINOCCHIO_ATOL)


def _stance_jacobian(model: GeneratedModel, domain: str, q: np.ndarray) -> np.ndarray:
    stance = model.meta["domains"][model.domains.index(domain)]["stance"]
    return model.J_e(stance, q)[:, model.n_t :]


def test_pinned_model_is_extended_model_with_foot_held(model: GeneratedModel) -> None:
    """M_v = J^T M_e J and h_v = J^T (h_e + M_e dJ dq) with J = [-J_st; I].

    dJ dq comes from central differences of the stance-foot Jacobian along dq, an
    independent route to the foot's bias acceleration.
    """
    n = model.n_q
    for domain in model.domains:
        for q, dq in random_states(n, 5):
            Jst = _stance_jacobian(model, domain, q)
            J = np.vstack([-Jst, np.eye(n)])
            Me = model.M_e(q)
            assert_allclose(model.M(domain, q), J.T @ Me @ J, rtol=1e-12, atol=1e-12)
            dJ = (
                _stance_jacobian(model, domain, q + FD_STEP * dq)
                - _stance_jacobian(model, domain, q - FD_STEP * dq)
            ) / (2 * FD_STEP)
            acc_e = np.concatenate([-dJ @ dq, np.zeros(n)])
            dqe = J @ dq
            expected = J.T @ (model.h_e(q, dqe) + Me @ acc_e)
            scale = np.max(np.abs(expected))
            assert_allclose(model.h(domain, q, dq), expected, rtol=0, atol=FD_RTOL * scale)


def test_energy_conserved_along_unforced_flow(model: GeneratedModel) -> None:
    """T + V stays constant for one second of passive pinned motion (no impacts)."""
    domain = model.domains[0]
    q0, dq0 = random_states(model.n_q, 1, seed=3)[0]
    q0 = 0.3 * q0
    dq0 = 0.3 * dq0
    x0 = np.concatenate([q0, dq0])
    sol = solve_ivp(
        lambda _t, x: model.f(domain, x),
        (0.0, 1.0),
        x0,
        method="DOP853",
        rtol=INTEGRATOR_TOL,
        atol=INTEGRATOR_TOL,
        dense_output=False,
        t_eval=np.linspace(0.0, 1.0, 21),
    )
    assert sol.success, sol.message
    energies = np.array([sum(model.energy(domain, x)) for x in sol.y.T])
    T0, V0 = model.energy(domain, x0)
    scale = abs(T0) + abs(V0)
    drift = np.max(np.abs(energies - energies[0])) / scale
    assert drift <= ENERGY_DRIFT_REL, f"relative energy drift {drift:.2e}"
    # The motion is not trivial: energy moved between kinetic and potential.
    kinetic = np.array([model.energy(domain, x)[0] for x in sol.y.T])
    assert np.ptp(kinetic) > 1e-3 * scale


def _impact_states(model: GeneratedModel, domain: str, count: int) -> list[np.ndarray]:
    """Seeded states with the swing foot on the ground moving down (s = 0, sigma < 0)."""
    states = []
    rng = np.random.default_rng(11)
    while len(states) < count:
        q = rng.uniform(-0.6, 0.6, model.n_q)
        dq = rng.uniform(-1.5, 1.5, model.n_q)
        # Newton on the coordinate that moves the swing foot most vertically.
        k = int(np.argmax(np.abs(model.J_swing(domain, q)[2])))
        for _ in range(50):
            s, _ = model.guard(domain, np.concatenate([q, dq]))
            Jz = model.J_swing(domain, q)[2, k]
            if abs(Jz) < 1e-6:
                break
            q[k] -= s / Jz
            if abs(s) < 1e-13:
                break
        s, sigma = model.guard(domain, np.concatenate([q, dq]))
        if abs(s) < 1e-12 and sigma < 0:
            states.append(np.concatenate([q, dq]))
    return states


def test_impact_new_stance_foot_at_rest(model: GeneratedModel) -> None:
    for domain in model.domains:
        nxt = model.next_domain(domain)
        for x in _impact_states(model, domain, 5):
            x_plus, impulse = model.impact(domain, x)
            q_plus, dq_plus = x_plus[: model.n_q], x_plus[model.n_q :]
            # In the next domain the old swing foot is the stance foot: its velocity in
            # the floating model with the base velocity implied by that domain must vanish;
            # the old stance foot must lift off (it is the next swing foot).
            stance = model.meta["domains"][model.domains.index(nxt)]["stance"]
            vb = model.base_velocity(nxt, q_plus, dq_plus)
            dqe = np.concatenate([vb, dq_plus])
            v_new_stance = model.J_e(stance, q_plus) @ dqe
            assert_allclose(v_new_stance, 0.0, atol=IMPACT_FOOT_VELOCITY_ATOL)
            T_minus, _ = model.energy(domain, x)
            T_plus, _ = model.energy(nxt, x_plus)
            assert T_plus <= T_minus * (1 + 1e-12), "a rigid impact cannot add kinetic energy"
            assert impulse.shape == (model.n_t,)


def _angular_momentum_about(model: GeneratedModel, domain: str, x: np.ndarray, point: str) -> float:
    """Planar angular momentum about a named point (kg m^2/s), from M_e.

    A rigid rotation of the whole robot about ``point`` at unit rate is the qe-velocity
    xi = (e_x cross (p_base - c), 1, 0...); the momentum conjugate to it is xi^T M_e dqe.
    """
    q, dq = x[: model.n_q], x[model.n_q :]
    qe = np.concatenate([np.zeros(model.n_t), q])
    c = model.points_e(qe)[point]
    r = -c  # base origin (at 0) minus c, (y, z) components below
    xi = np.zeros(model.n_qe)
    xi[0], xi[1] = -r[2], r[1]  # e_x cross (0, ry, rz) = (0, -rz, ry)
    base_angle = model.coordinates.index(model.meta["base_coordinates"][0])
    xi[model.n_t + base_angle] = 1.0
    dqe = np.concatenate([model.base_velocity(domain, q, dq), dq])
    return float(xi @ model.M_e(q) @ dqe)


@pytest.mark.parametrize("name", ["compass", "fivelink"])
def test_planar_impact_conserves_angular_momentum_about_impact_point(name: str) -> None:
    import importlib

    model: GeneratedModel = importlib.import_module(f"generated.{name}").model
    for domain in model.domains:
        d = model.meta["domains"][model.domains.index(domain)]
        nxt = model.next_domain(domain)
        for x in _impact_states(model, domain, 5):
            before = _angular_momentum_about(model, domain, x, d["swing"])
            x_plus, _ = model.impact(domain, x)
            stance_next = model.meta["domains"][model.domains.index(nxt)]["stance"]
            after = _angular_momentum_about(model, nxt, x_plus, stance_next)
            assert_allclose(
                after, before, rtol=IMPACT_MOMENTUM_RTOL, atol=IMPACT_MOMENTUM_RTOL * abs(before)
            )


def _central(fun, x: np.ndarray, direction: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    return (np.asarray(fun(x + FD_STEP * direction)) - np.asarray(fun(x - FD_STEP * direction))) / (
        2 * FD_STEP
    )


def test_guard_com_and_rates_match_finite_differences(model: GeneratedModel) -> None:
    """sigma = ds/dt, ds/dx, and v_com = d p_com/dt, by central differences along dq."""
    for domain in model.domains:
        for q, dq in random_states(model.n_q, 3):
            x = np.concatenate([q, dq])
            s_rate = _central(
                lambda qq, d=domain, v=dq: model.guard(d, np.concatenate([qq, v]))[0], q, dq
            )
            assert_allclose(model.guard(domain, x)[1], s_rate, rtol=FD_RTOL, atol=FD_RTOL)
            grad = model.guard_gradient(domain, x)
            assert_allclose(grad[: model.n_q] @ dq, s_rate, rtol=FD_RTOL, atol=FD_RTOL)
            v_fd = _central(
                lambda qq, d=domain, v=dq: model.com(d, np.concatenate([qq, v]))[0], q, dq
            )
            assert_allclose(model.com(domain, x)[1], v_fd, rtol=FD_RTOL, atol=FD_RTOL)


def test_ground_reaction_equals_floating_model_base_rows(model: GeneratedModel) -> None:
    """F from Newton's law for the whole robot equals M_e[t] ddq_e + h_e[t] (base rows)."""
    rng = np.random.default_rng(5)
    n, nt = model.n_q, model.n_t
    for domain in model.domains:
        for q, dq in random_states(n, 3):
            u = rng.uniform(-5, 5, model.n_u)
            x = np.concatenate([q, dq])
            acc = model.ddq(domain, q, dq, u)
            Jst = _stance_jacobian(model, domain, q)
            dJ = _central(lambda qq, d=domain: _stance_jacobian(model, d, qq), q, dq)
            acc_e = np.concatenate([-Jst @ acc - dJ @ dq, acc])
            dqe = np.concatenate([-Jst @ dq, dq])
            base_rows = model.M_e(q)[:nt] @ acc_e + model.h_e(q, dqe)[:nt]
            F = model.grf(domain, x, u)
            rows = [("xyz".index(a)) for a in model.meta["translation_axes"]]
            scale = np.max(np.abs(base_rows))
            assert_allclose(F[rows], base_rows, rtol=0, atol=FD_RTOL * scale)


def test_body_euler_angles_rebuild_rotations(model: GeneratedModel) -> None:
    def rot(axis: int, t: float) -> np.ndarray:
        c, s = np.cos(t), np.sin(t)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        R = np.eye(3)
        R[i, i] = R[j, j] = c
        R[i, j], R[j, i] = -s, s
        return R

    for q, _ in random_states(model.n_q, 5):
        rotations = model.body_rotations(q)
        for body, (yaw, roll, pitch) in model.body_euler(q).items():
            R = rot(2, yaw) @ rot(1, roll) @ rot(0, pitch)
            assert_allclose(R, rotations[body], atol=1e-12)
            assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_phase_terms_match_finite_differences(model: GeneratedModel) -> None:
    """dtau/dq and the bias of d2tau/dt2, by central differences along the flow."""
    for domain in model.domains:
        for q, dq in random_states(model.n_q, 3):
            x = np.concatenate([q, dq])
            tau, dtau, bias = model.phase_terms(domain, x)
            assert tau == pytest.approx(model.phase(domain, q), abs=1e-15)
            rate_fd = _central(lambda qq, d=domain: model.phase(d, qq), q, dq)
            assert_allclose(dtau @ dq, rate_fd, rtol=FD_RTOL, atol=FD_RTOL)
            # Along q(t) = q + t dq (zero acceleration), d2tau/dt2 is the bias term.
            second = (
                model.phase(domain, q + FD_STEP * dq)
                - 2 * tau
                + model.phase(domain, q - FD_STEP * dq)
            ) / FD_STEP**2
            assert_allclose(bias, second, rtol=FD2_TOL, atol=FD2_TOL)


# --- misuse: one-line errors naming the model, the argument or the domain ---------------


def _one_line(exc: BaseException, *needles: str) -> None:
    message = str(exc)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


@pytest.mark.parametrize(
    "call",
    [
        lambda m, x: m.impact("flight", x),
        lambda m, x: m.base_velocity("flight", x[: m.n_q], x[m.n_q :]),
        lambda m, x: m.next_domain("flight"),
        lambda m, x: m.guard("flight", x),
        lambda m, x: m.dynamics("flight", x),
        lambda m, x: m.energy("flight", x),
        lambda m, x: m.impact_function("flight"),
    ],
)
def test_unknown_domain(model: GeneratedModel, call) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(UnknownDomain) as info:
        call(model, np.zeros(model.n_x))
    _one_line(info.value, model.name, "'flight'", *model.domains)
    assert isinstance(info.value, KeyError)  # what callers caught before


def test_wrong_shapes_name_the_argument(model: GeneratedModel) -> None:
    d, n = model.domains[0], model.n_q
    q, x = np.zeros(n), np.zeros(model.n_x)
    cases = [
        (lambda: model.M(d, np.zeros(n + 1)), "'q'", f"({n},)"),
        (lambda: model.M(d, 0.5), "'q'", f"({n},)"),  # a scalar must not broadcast
        (lambda: model.h(d, q, np.zeros(n - 1)), "'dq'", f"({n},)"),
        (lambda: model.dynamics(d, np.zeros(n)), "'x'", f"({2 * n},)"),
        (lambda: model.dynamics(d, x, np.zeros(model.n_u + 1)), "'u'", f"({model.n_u},)"),
        (lambda: model.h(d, q, q, [0.0, 0.1]), "'p'", "(1,)"),
    ]
    for call, arg, shape in cases:
        with pytest.raises(ShapeError) as info:
            call()
        _one_line(info.value, model.name, arg, shape)


def test_missing_package_names_its_path(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ModelgenError) as info:
        GeneratedModel(tmp_path / "nothing")
    _one_line(info.value, str(tmp_path / "nothing" / "model.json"))


def test_runtime_does_not_import_the_generator() -> None:
    code = (
        "import sys, generated.compass\n"
        "bad = [m for m in ('sympy', 'jinja2', 'modelgen.emit') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
