"""Periodic state feedback (synth.synthesis.periodic) on planted systems with known answers.

Closed forms used here (``N = 2`` scalar phases ``x_{d+1} = a_d x_d + b_d u_d``):

* An uncontrollable scalar mode with ``(a_0, a_1)``: the weights ``w_0, w_1`` must give
  ``a_0^2 w_0 <= r^2 w_1`` and ``a_1^2 w_1 <= r^2 w_0``, so with the ratio
  ``q = w_1 / w_0`` in ``[1/kappa, kappa]`` the least rate is
  ``r^2 = min_q max(a_0^2 / q, a_1^2 q)``: ``sqrt(|a_0 a_1|)`` when
  ``|a_0 / a_1| <= kappa``, else ``|a_0| / sqrt(kappa)``.
* A stride that is deadbeat but not step-wise: ``b_0 = 1``, ``b_1 = 0``. ``u_0 = -a_0 x_0``
  zeroes ``x_1``, but step 1 still needs ``a_1^2 w_1 <= r^2 w_0``: the least rate is
  ``|a_1| / sqrt(kappa)``.
* The region of ``x_{d+1} = diag(a) x_d + u_d`` (both phases equal) at rate ``r``: the
  problem is invariant under sign flips of coordinates and under the phase shift, so
  an optimum is diagonal and the same in both phases. Channel ``i`` needs
  ``|a_i + k_i| <= r`` and ``k_i^2 w_i <= sigma`` with ``w_i >= 1``, so
  ``sigma = max_i (|a_i| - r)^2`` and the radius is ``beta_max / max_i (|a_i| - r)``.

Certificates are recomputed here from ``K`` and ``W`` (block LMI eigenvalues, products of
the closed-loop matrices), not read off the result; the LQR is compared with scipy's
DARE of the system lifted to one stride.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg

from synth.errors import BMIInfeasible, SynthesisError
from synth.synthesis import (
    PeriodicLMI,
    PeriodicLQR,
    check_periodic,
    closed_loop,
    impulse_bounds,
    monodromy,
    periodic_lmi,
    periodic_lqr,
    smallest_rate,
)
from synth.synthesis.bmi import CHECK_RTOL, KAPPA
from synth.synthesis.periodic import RATE_ATOL, SOLVE_TIGHTENING
from tests.tolerances import PERIODIC_DARE_RTOL, PERIODIC_SDP_RTOL

SEED = 20260335


def random_system(dims: tuple[int, ...], inputs: tuple[int, ...], seed: int, scale: float = 1.3):
    """Random A_d (n_{d+1}, n_d), B_d (n_{d+1}, m_d): generically controllable, unstable."""
    rng = np.random.default_rng(seed)
    N = len(dims)
    A = [
        rng.standard_normal((dims[(d + 1) % N], dims[d])) * scale / np.sqrt(dims[d])
        for d in range(N)
    ]
    B = [rng.standard_normal((dims[(d + 1) % N], inputs[d])) for d in range(N)]
    return A, B


def lifted_dare(A, B, Q, R, phase: int):
    """(P_phase, K_phase) from scipy's DARE of the system lifted to one stride from ``phase``.

    Lifted state x (at ``phase``), input U = (u_phase, ..., u_phase+N-1); over the stride
    x_k = Phi_k x + Gamma_k U, so the cost is x^T Ql x + 2 x^T Sl U + U^T Rl U.
    """
    N = len(A)
    order = [(phase + k) % N for k in range(N)]
    widths = [B[i].shape[1] for i in order]
    offsets = np.concatenate([[0], np.cumsum(widths)])
    n0 = A[order[0]].shape[1]
    Phi, Gam = np.eye(n0), np.zeros((n0, offsets[-1]))
    Ql = np.zeros((n0, n0))
    Sl = np.zeros((n0, offsets[-1]))
    Rl = scipy.linalg.block_diag(*[R[i] for i in order])
    for k, i in enumerate(order):
        Ql += Phi.T @ Q[i] @ Phi
        Sl += Phi.T @ Q[i] @ Gam
        Rl += Gam.T @ Q[i] @ Gam
        E = np.zeros((A[i].shape[0], offsets[-1]))
        E[:, offsets[k] : offsets[k + 1]] = B[i]
        Phi, Gam = A[i] @ Phi, A[i] @ Gam + E
    X = scipy.linalg.solve_discrete_are(Phi, Gam, Ql, Rl, s=Sl)
    F = np.linalg.solve(Rl + Gam.T @ X @ Gam, Gam.T @ X @ Phi + Sl.T)
    return X, -F[: widths[0]]


def assert_certificate(A, B, res: PeriodicLMI, kappa: float = KAPPA) -> None:
    """Recompute the certificate from (K, W, rate) with numpy here."""
    N, r = len(A), res.rate
    Acl = [A[d] + B[d] @ res.K[d] for d in range(N)]
    lam = [np.linalg.eigvalsh(W) for W in res.W]
    assert min(e[0] for e in lam) >= 1 - CHECK_RTOL
    assert max(e[-1] for e in lam) <= kappa * (1 + CHECK_RTOL)
    for d in range(N):
        G = Acl[d] @ res.W[d]
        lmi = np.block([[r**2 * res.W[d], G.T], [G, res.W[(d + 1) % N]]])
        assert np.linalg.eigvalsh(lmi)[0] >= -CHECK_RTOL * np.linalg.norm(lmi, 2)
    # rho of the stride map <= r^N and ||Phi(d+k, d)|| <= sqrt(cond) r^k, by products here
    M = np.linalg.multi_dot(Acl[::-1]) if N > 1 else Acl[0]
    assert np.max(np.abs(np.linalg.eigvals(M))) <= r**N * (1 + CHECK_RTOL) + 1e-6
    bound = math.sqrt(max(e[-1] for e in lam) / min(e[0] for e in lam))
    assert bound == pytest.approx(res.transient_certified, rel=1e-12)
    for d in range(N):
        Phi = np.eye(Acl[d].shape[1])
        for k in range(1, 60):
            Phi = Acl[(d + k - 1) % N] @ Phi
            assert np.linalg.norm(Phi, 2) <= bound * r**k * (1 + CHECK_RTOL) + 1e-12


# ----------------------------------------------------------------------------- LQR


@pytest.mark.parametrize(
    ("dims", "inputs"), [((4, 4), (2, 2)), ((3, 2, 4), (1, 2, 2)), ((3,), (1,))]
)
def test_lqr_matches_lifted_dare_at_every_phase(dims, inputs) -> None:
    A, B = random_system(dims, inputs, SEED)
    rng = np.random.default_rng(SEED + 1)
    Q = []
    for n in dims:
        F = rng.standard_normal((n, n))
        Q.append(F @ F.T + np.eye(n))
    R = [np.eye(m) * (1 + d) for d, m in enumerate(inputs)]
    res = periodic_lqr(A, B, Q, R)
    assert res.riccati_residual <= PERIODIC_DARE_RTOL
    for phase in range(len(dims)):
        X, K = lifted_dare(A, B, Q, R, phase)
        np.testing.assert_allclose(res.P[phase], X, rtol=PERIODIC_DARE_RTOL, atol=0)
        np.testing.assert_allclose(res.K[phase], K, rtol=PERIODIC_DARE_RTOL, atol=1e-12)
    Acl = closed_loop(A, B, res.K)
    rho = float(np.max(np.abs(np.linalg.eigvals(monodromy(Acl)))))
    assert res.spectral_radius == pytest.approx(rho, rel=1e-12) and rho < 1


def test_lqr_refuses_an_unstabilizable_system() -> None:
    # x = (z, y): z uncontrollable with stride eigenvalue 1.2 * 1.5 > 1
    A = [np.array([[1.2, 0.0], [1.0, 0.5]]), np.array([[1.5, 0.0], [0.0, 0.5]])]
    B = [np.array([[0.0], [1.0]])] * 2
    with pytest.raises(SynthesisError, match="did not converge") as err:
        periodic_lqr(A, B, [np.eye(2)] * 2, [np.eye(1)] * 2)
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------------------- LMI


def uncontrollable(a0: float, a1: float):
    """z uncontrollable (a0, a1) feeding an actuated y."""
    A = [np.array([[a0, 0.0], [0.5, 2.0]]), np.array([[a1, 0.0], [-1.0, 1.5]])]
    return A, [np.array([[0.0], [1.0]])] * 2


@pytest.mark.parametrize(
    ("kappa", "expected"), [(KAPPA, math.sqrt(0.9 * 0.4)), (1.5625, 0.9 / math.sqrt(1.5625))]
)
def test_bisection_finds_the_rate_an_uncontrollable_mode_allows(kappa, expected) -> None:
    A, B = uncontrollable(0.9, 0.4)
    res = smallest_rate(A, B, kappa=kappa)
    assert expected * (1 - CHECK_RTOL) <= res.rate <= expected + RATE_ATOL
    assert_certificate(A, B, res, kappa)
    # the uncontrollable stride eigenvalue 0.36 is the closed loop's whole spectral radius
    assert res.spectral_radius == pytest.approx(0.36, rel=1e-9)


@pytest.mark.parametrize("kappa", [900.0, 100.0])
def test_deadbeat_stride_rate_is_set_by_kappa(kappa) -> None:
    A = [np.array([[2.0]]), np.array([[3.0]])]
    B = [np.array([[1.0]]), np.array([[0.0]])]
    res = smallest_rate(A, B, kappa=kappa)
    expected = 3.0 / math.sqrt(kappa)
    assert expected * (1 - CHECK_RTOL) <= res.rate <= expected + RATE_ATOL
    assert_certificate(A, B, res, kappa)
    # step 0 nearly cancels a_0: |2 + k_0| <= r sqrt(w_1 / w_0) <= r
    assert abs(2.0 + res.K[0][0, 0]) <= res.rate
    assert res.spectral_radius <= res.rate**2


def test_fully_actuated_system_reaches_a_rate_near_zero() -> None:
    A, _ = random_system((3, 3), (3, 3), SEED + 2)
    B = [np.eye(3), np.diag([1.0, 2.0, 0.5])]
    res = smallest_rate(A, B)
    assert res.rate <= 2 * RATE_ATOL
    assert_certificate(A, B, res)
    for d in range(2):  # K_d ~ -B_d^-1 A_d: the closed loop is ~0 each step
        Acl = A[d] + B[d] @ res.K[d]
        assert np.linalg.norm(Acl, 2) <= res.transient_certified * res.rate * (1 + CHECK_RTOL)


@pytest.mark.parametrize(("dims", "inputs"), [((5, 5), (2, 2)), ((3, 4), (1, 2))])
def test_random_certificate_rechecked_in_numpy(dims, inputs) -> None:
    A, B = random_system(dims, inputs, SEED + 3)
    best = smallest_rate(A, B)
    assert_certificate(A, B, best)
    res = periodic_lmi(A, B, min(1.0, 1.2 * best.rate))  # min kappa at a slower rate
    assert_certificate(A, B, res)
    assert res.W_condition <= best.W_condition
    assert res.achieved_rate <= res.rate * (1 + CHECK_RTOL) and res.lmi_margin > -CHECK_RTOL
    Acl = closed_loop(A, B, res.K)
    for d in range(len(dims)):
        M = monodromy(Acl, d)
        powers = [np.linalg.norm(np.linalg.matrix_power(M, j), 2) for j in range(1, 80)]
        assert res.transient_bounds[d] == pytest.approx(max(powers), rel=1e-9)
        assert max(powers) <= res.transient_certified


def test_region_radius_matches_its_closed_form() -> None:
    a = np.diag([1.5, -1.2, 0.9])
    I3 = np.eye(3)
    rate, beta = 0.5, 0.2
    res = periodic_lmi([a, a], [I3, I3], rate, beta_max=beta)
    solved = rate * (1.0 - SOLVE_TIGHTENING)  # the SDP's rate: certified with room to spare
    assert res.radius == pytest.approx(beta / (1.5 - solved), rel=PERIODIC_SDP_RTOL)
    assert res.input_gain == pytest.approx(1.5 - solved, rel=PERIODIC_SDP_RTOL)
    assert_certificate([a, a], [I3, I3], res)


def test_input_bound_holds_along_trajectories_from_the_region_boundary() -> None:
    A, B = random_system((4, 4), (2, 2), SEED + 4)
    best = smallest_rate(A, B)
    beta = 0.05
    res = periodic_lmi(A, B, min(1.0, 1.1 * best.rate), beta_max=beta)
    assert_certificate(A, B, res)
    rng = np.random.default_rng(SEED + 5)
    L0 = np.linalg.cholesky(res.level * res.W[0])
    starts = [L0 @ v / np.linalg.norm(v) for v in rng.standard_normal((40, 4))]
    # the worst start for each input row: x = level W k^T / sqrt(level k W k^T)
    for k in res.K[0]:
        starts.append(res.level * res.W[0] @ k / math.sqrt(res.level * k @ res.W[0] @ k))
    peak = 0.0
    for x0 in starts:
        x = x0
        V0 = x @ np.linalg.solve(res.W[0], x)
        assert V0 <= res.level * (1 + 1e-9)
        for step in range(30):
            d = step % 2
            u = res.K[d] @ x
            peak = max(peak, float(np.max(np.abs(u))))
            assert np.max(np.abs(u)) <= beta * (1 + CHECK_RTOL)
            x = A[d] @ x + B[d] @ u
            V = x @ np.linalg.solve(res.W[(d + 1) % 2], x)
            assert V <= res.rate ** (2 * step + 2) * V0 * (1 + CHECK_RTOL) + 1e-300
    assert peak == pytest.approx(beta, rel=PERIODIC_SDP_RTOL)  # the bound is attained
    # every state inside the guaranteed ball lies in E_0 and E_1
    for W in res.W:
        assert res.radius**2 * np.linalg.eigvalsh(np.linalg.inv(W))[-1] <= res.level * (1 + 1e-12)


def test_impulse_bounds_hold_along_impulse_sequences() -> None:
    A, B = random_system((4, 4), (2, 2), SEED + 11)
    beta = 0.05
    res = periodic_lmi(A, B, min(1.0, 1.1 * smallest_rate(A, B).rate), beta_max=beta)
    rng = np.random.default_rng(SEED + 12)
    E = [rng.standard_normal((4, 2)), np.zeros((4, 0))]  # pushes only in step 0
    bounds = impulse_bounds(A, res, E)
    assert bounds.single is not None and bounds.persistent is not None
    assert bounds.single[1] == math.inf
    # e_0 = ||L_1^-1 E_0||, computed here: the worst single impulse lands on E_1's boundary
    L1 = np.linalg.cholesky(res.W[1])
    Vt = np.linalg.svd(np.linalg.solve(L1, E[0]))[2]
    w = bounds.single[0] * Vt[0]
    jump = E[0] @ w
    assert jump @ np.linalg.solve(res.W[1], jump) == pytest.approx(res.level, rel=1e-9)
    # persistent impulses of the bound's size at every step 0 never leave the region
    # nor break |u| <= beta; from x = 0, random impulses of norm <= 1 obey the ISS gain
    x, z = np.zeros(4), np.zeros(4)
    for step in range(60):
        d = step % 2
        u = res.K[d] @ x
        assert np.max(np.abs(u)) <= beta * (1 + CHECK_RTOL)
        assert x @ np.linalg.solve(res.W[d], x) <= res.level * (1 + CHECK_RTOL)
        assert np.linalg.norm(z) <= bounds.iss_gain * (1 + CHECK_RTOL)
        if d == 0:
            v = rng.standard_normal(2)
            x = A[0] @ x + B[0] @ u + E[0] @ (bounds.persistent * v / np.linalg.norm(v))
            z = (A[0] + B[0] @ res.K[0]) @ z + E[0] @ (v / max(1.0, np.linalg.norm(v)))
        else:
            x, z = A[1] @ x + B[1] @ u, (A[1] + B[1] @ res.K[1]) @ z
    # with E = I the single-impulse tolerance is the next region's smallest semi-axis
    full = impulse_bounds(A, res, [np.eye(4)] * 2)
    assert full.single == pytest.approx(res.semi_axes[::-1], rel=1e-12)


def test_infeasible_rate_gives_one_line() -> None:
    A, B = uncontrollable(0.9, 0.4)
    with pytest.raises(BMIInfeasible, match=r"infeasible at rate 0\.5 ") as err:
        periodic_lmi(A, B, 0.5)
    assert "\n" not in str(err.value)
    unstable, B = uncontrollable(1.2, 1.5)
    with pytest.raises(BMIInfeasible, match="no certificate at rate 1") as err:
        smallest_rate(unstable, B)
    assert "\n" not in str(err.value)


def test_check_refuses_a_wrong_certificate() -> None:
    A, B = random_system((4, 4), (2, 2), SEED + 6)
    res = smallest_rate(A, B)
    args = (A, B, res.K, res.W, res.rate, res.kappa)
    assert check_periodic(*args).achieved_rate == pytest.approx(res.achieved_rate, rel=1e-12)
    with pytest.raises(SynthesisError, match="exceeds the rate") as err:
        check_periodic(A, B, res.K, res.W, 0.9 * res.rate, res.kappa)
    assert "\n" not in str(err.value)
    bumped = (res.K[0] + 0.05, res.K[1])
    with pytest.raises(SynthesisError, match="exceeds the rate"):
        check_periodic(A, B, bumped, res.W, res.rate, res.kappa)
    with pytest.raises(SynthesisError, match="not in \\[1, kappa"):
        check_periodic(A, B, res.K, res.W, res.rate, res.W_condition / 2)


def test_modulo_a_neutral_direction() -> None:
    # coordinate 0 is a heading: A e_0 = e_0, and it feeds nothing else
    Ar, Br = random_system((3, 3), (2, 2), SEED + 7)
    rng = np.random.default_rng(SEED + 8)
    A = [
        np.block([[np.ones((1, 1)), rng.standard_normal((1, 3))], [np.zeros((3, 1)), a]])
        for a in Ar
    ]
    B = [np.vstack([rng.standard_normal((1, 2)), b]) for b in Br]
    V = [np.eye(4)[:, 1:]] * 2
    res = smallest_rate(A, B, basis=V)
    direct = smallest_rate(Ar, Br)
    assert res.rate == direct.rate  # the same SDPs on the same reduced matrices
    for d in range(2):
        assert np.all(res.K[d][:, 0] == 0.0)
        np.testing.assert_array_equal(res.K[d][:, 1:], direct.K[d])
    assert res.spectral_radius <= res.rate**2
    assert res.spectral_radius_full == pytest.approx(1.0, rel=1e-9)  # the heading stays
    check_periodic(A, B, res.K, res.W, res.rate, res.kappa, basis=V)
    lqr = periodic_lqr(A, B, [np.eye(4)] * 2, [np.eye(2)] * 2, basis=V)
    assert lqr.spectral_radius < 1 and np.all(lqr.K[0][:, 0] == 0.0)
    assert lqr.spectral_radius_full == pytest.approx(1.0, rel=1e-9)
    A[0][2, 0] = 0.3  # the heading now feeds a stabilised coordinate
    with pytest.raises(SynthesisError, match=r"couples the neutral directions") as err:
        smallest_rate(A, B, basis=V)
    assert "\n" not in str(err.value)


def test_bad_input_gives_one_line() -> None:
    A, B = random_system((3, 3), (1, 1), SEED + 9)
    cases = [
        (lambda: periodic_lmi(A, B[:1], 0.5), "B has 1 phases"),
        (lambda: periodic_lmi([A[0], A[1][:2]], B, 0.5), "rows of A"),
        (lambda: periodic_lmi(A, B, 1.5), "rate must be in"),
        (lambda: periodic_lmi(A, B, 0.5, kappa=0.5), "kappa must be"),
        (lambda: periodic_lmi(A, B, 0.5, beta_max=-1.0), "beta_max must be"),
        (lambda: periodic_lmi(A, B, 0.5, basis=[np.ones((3, 2))] * 2), "orthonormal"),
        (lambda: periodic_lqr(A, B, [np.eye(3)] * 2, [-np.eye(1)] * 2), "R\\[0\\] is not"),
    ]
    for call, message in cases:
        with pytest.raises(SynthesisError, match=message) as err:
            call()
        assert "\n" not in str(err.value)


def test_results_round_trip_through_json() -> None:
    A, B = random_system((3, 3), (1, 1), SEED + 10)
    res = periodic_lmi(A, B, 0.95, beta_max=0.1)
    back = PeriodicLMI.from_dict(json.loads(json.dumps(res.to_dict(), allow_nan=False)))
    for a, b in zip(back.K + back.W, res.K + res.W, strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.radius == res.radius and back.beta_max == res.beta_max and back.basis is None
    lqr = periodic_lqr(A, B, [np.eye(3)] * 2, [np.eye(1)] * 2)
    back_lqr = PeriodicLQR.from_dict(json.loads(json.dumps(lqr.to_dict())))
    assert back_lqr.sweeps == lqr.sweeps and back_lqr.transient_bounds == lqr.transient_bounds
    stable = [0.5 * np.eye(2)] * 2  # no inputs at all: the region is unbounded
    free = periodic_lmi(stable, [np.zeros((2, 0))] * 2, 0.6, beta_max=0.1)
    assert free.radius == math.inf
    record = free.to_dict()
    json.dumps(record, allow_nan=False)
    assert PeriodicLMI.from_dict(record).input_gain == free.input_gain
    with pytest.raises(SynthesisError, match="missing field 'rate'"):
        PeriodicLMI.from_dict({k: v for k, v in record.items() if k != "rate"})
