"""Passive period-one compass gait at 3 deg: synth vs an independent closed-form reference.

Reference: A. Goswami, B. Thuilot, B. Espiau, "A study of the passive gait of a
compass-like biped robot: symmetry and chaos", International Journal of Robotics
Research 17(12):1282-1301, 1998 -- the closed-form equations of motion of the compass in
absolute angles ``theta = (theta_ns, theta_s)`` (swing, stance leg, from the vertical),

    M(theta) theta'' + N(theta, theta') theta' + g(theta) = 0,
    M = [[m b^2, -m l b cos(ts - tns)], [-m l b cos(ts - tns), (mH + m) l^2 + m a^2]],
    N = [[0, m l b sin(ts - tns) ts'], [-m l b sin(ts - tns) tns', 0]],
    g = [m b sin(tns), -(mH l + m a + m l) sin(ts)] * g0,

and their transition (heel-strike) equations: legs swap, ``theta+ = (theta_s-,
theta_ns-)``, and ``Q+(alpha) theta'+ = Q-(alpha) theta'-`` with the half inter-leg angle
``alpha = (theta_ns- - theta_s-) / 2``,

    Q- = [[-m a b, -m a b + (mH l^2 + 2 m a l) cos(2 alpha)], [0, -m a b]],
    Q+ = [[m b (b - l cos(2 alpha)), m l (l - b cos(2 alpha)) + m a^2 + mH l^2],
          [m b^2, -m b l cos(2 alpha)]]

(rows: angular momentum of the whole robot about the new stance foot, and of the old
stance leg about the hip, both conserved through the impact). Parameters m = 5 kg,
mH = 10 kg, a = b = 0.5 m, l = 1 m, slope phi = 3 deg, g0 = 9.81 m/s^2 (compass.toml).
The angles are positive counter-clockwise with foot-to-hip directions
``(-sin theta, cos theta)`` (this is the convention in which the equations above are
the Lagrange equations; checked symbolically while writing this test), the robot walks
toward +x down the slope, and the swing foot meets the slope in front of the stance
foot when ``theta_ns + theta_s + 2 phi = 0`` with ``alpha > 0``. The mirrored convention
(walking toward -x) changes every sign of ``theta`` and leaves the equations invariant.

Everything of the reference -- dynamics, transition, integration, event location,
Newton, finite differences -- is written out below with numpy/scipy only; it does not
use ``modelgen``, ``generated`` or ``synth``.

Coordinates. compass.toml measures angles in the slope frame (z normal to the slope,
+y downhill, gravity tilted by phi) from the slope normal, counter-clockwise (+y toward
+z), foot1 -> hip = (-sin th1, cos th1), and th1 + th2 is leg2's absolute angle. The true
vertical is the slope normal rotated by +phi, so an absolute angle from the vertical is
``theta = th - phi`` and

    th1 = theta_s + phi,  th2 = theta_ns - theta_s,  dth1 = theta_s',  dth2 = theta_ns' - theta_s'.

(The heel-strike branch th2 = -2 th1 of ``s = cos th1 - cos(th1 + th2) = 0`` is exactly
``theta_ns + theta_s + 2 phi = 0``.) The map is affine, so the Poincare Jacobians are
similar (``J_ours = A J_ref A^-1``) and have the same eigenvalues.

Eigenvalues. Both Jacobians are central differences of the full-state map (4 x 4, same
step). One eigenvalue is ~0: the map sends a neighbourhood onto the 3-dimensional
post-impact surface and is constant along the flow (``DP f(x*) = 0``: starting later on
the same orbit reaches the same impact), so ``f(x*)`` spans its kernel; the other three
are the eigenvalues of the map restricted to the section. Goswami et al. report a stable
period-one gait at 3 deg; a second, unstable period-one gait with a shorter step exists
too (the short/long gait pair of passive walkers) and is checked the same way.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from generated.compass import model
from synth.sim.poincare_map import FixedPoint, fixed_point

# ---------------------------------------------------------------- tolerances (why)
#: Newton's stopping residual ||P(x) - x||_inf (issue target); P is computed with
#: DOP853 at 1e-12, whose error (~1e-12) sits two orders below it.
NEWTON_RESIDUAL = 1e-10
#: Fixed point, ours vs reference (issue target): both residuals are <= 1e-10 and the
#: fixed point is well conditioned (|1 - lambda| >= 0.4 for every eigenvalue), so the two
#: agree to ~1e-10; 1e-8 leaves margin for the different integration error of the two.
FIXED_POINT_ATOL = 1e-8
#: Eigenvalues of the FD Jacobians (issue target): FD error ~ (1e-12 / FD_EPS + FD_EPS^2
#: |P'''|) ~ 1e-7 per entry; 1e-5 on the eigenvalues leaves two orders of margin.
EIGENVALUE_ATOL = 1e-5
#: The structurally zero eigenvalue is zero to the same FD accuracy.
ZERO_EIGENVALUE_ATOL = 1e-6
#: Step time: event location to 1e-13 s; integration error shifts it by ~1e-11 s.
PERIOD_ATOL = 1e-9
#: Central-difference step (rad, rad/s), the same for both implementations.
FD_EPS = 1e-5
#: Integrator tolerances, the same for both implementations.
RTOL = ATOL = 1e-12

# ---------------------------------------------------------------- reference model
M_LEG, M_HIP, A_LEN, B_LEN = 5.0, 10.0, 0.5, 0.5
L_LEG = A_LEN + B_LEN
G0 = 9.81
PHI = math.radians(3.0)
#: The reference looks for heel strike only after this time (s): until then the swing
#: leg is behind the stance leg (alpha < 0) for every state used here, so the transition
#: condition (swing leg in front) cannot hold; skipping it avoids the trivial root of
#: theta_ns + theta_s + 2 phi at t = 0 right after the previous impact.
REF_SKIP = 0.05


def ref_rhs(t: float, y: np.ndarray) -> list[float]:
    """Goswami et al. (1998) equations of motion, y = (theta_ns, theta_s, rates)."""
    tns, ts, dns, ds = y
    c, sn = math.cos(ts - tns), math.sin(ts - tns)
    m11 = M_LEG * B_LEN**2
    m12 = -M_LEG * L_LEG * B_LEN * c
    m22 = (M_HIP + M_LEG) * L_LEG**2 + M_LEG * A_LEN**2
    n1 = M_LEG * L_LEG * B_LEN * sn * ds * ds  # (N theta')_1
    n2 = -M_LEG * L_LEG * B_LEN * sn * dns * dns  # (N theta')_2
    g1 = M_LEG * B_LEN * math.sin(tns) * G0
    g2 = -(M_HIP * L_LEG + M_LEG * A_LEN + M_LEG * L_LEG) * math.sin(ts) * G0
    r1, r2 = -n1 - g1, -n2 - g2
    det = m11 * m22 - m12 * m12
    return [dns, ds, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det]


def ref_transition(y: np.ndarray) -> np.ndarray:
    """Heel strike: legs swap and theta'+ = (Q+)^-1 Q- theta'- (Goswami et al. 1998)."""
    tns, ts, dns, ds = y
    c2a = math.cos(tns - ts)  # cos(2 alpha), alpha = (theta_ns - theta_s) / 2
    m, mh, a, b, l = M_LEG, M_HIP, A_LEN, B_LEN, L_LEG  # noqa: E741 (paper notation)
    q_minus = np.array(
        [[-m * a * b, -m * a * b + (mh * l * l + 2 * m * a * l) * c2a], [0, -m * a * b]]
    )
    q_plus = np.array(
        [
            [m * b * (b - l * c2a), m * l * (l - b * c2a) + m * a * a + mh * l * l],
            [m * b * b, -m * b * l * c2a],
        ]
    )
    dplus = np.linalg.solve(q_plus, q_minus @ np.array([dns, ds]))
    return np.array([ts, tns, dplus[0], dplus[1]])


def ref_heel_strike(t: float, y: np.ndarray) -> float:
    """Transition condition theta_ns + theta_s + 2 phi (zero at heel strike)."""
    return float(y[0] + y[1] + 2.0 * PHI)


ref_heel_strike.terminal = True  # type: ignore[attr-defined]
ref_heel_strike.direction = -1  # type: ignore[attr-defined]


def ref_step(y0: np.ndarray) -> tuple[np.ndarray, float]:
    """One reference step: post-impact y0 -> (post-impact state, step time)."""
    opts = {"method": "DOP853", "rtol": RTOL, "atol": ATOL}
    first = solve_ivp(ref_rhs, (0.0, REF_SKIP), y0, **opts)
    sol = solve_ivp(
        ref_rhs, (REF_SKIP, 5.0), first.y[:, -1], events=ref_heel_strike, dense_output=True, **opts
    )
    assert sol.status == 1, "reference: no heel strike within 5 s"
    interp = sol.sol.interpolants[-1]
    t_hit = brentq(lambda t: ref_heel_strike(t, interp(t)), interp.t_min, interp.t_max, xtol=1e-13)
    y_minus = interp(t_hit)
    assert y_minus[0] > y_minus[1], "reference: heel strike with the swing leg behind"
    return ref_transition(y_minus), float(t_hit)


def ref_fixed_point(guess: tuple[float, float, float]) -> tuple[np.ndarray, float]:
    """Newton (central differences) on w = (theta_s, theta_ns', theta_s') of the section
    theta_ns = -theta_s - 2 phi; returns (post-impact fixed point, residual)."""

    def state(w: np.ndarray) -> np.ndarray:
        return np.array([-w[0] - 2.0 * PHI, w[0], w[1], w[2]])

    def section_map(w: np.ndarray) -> np.ndarray:
        return ref_step(state(w))[0][1:]

    w = np.array(guess, dtype=float)
    for _ in range(20):
        r = section_map(w) - w
        if np.max(np.abs(r)) <= 1e-12:
            break
        D = np.empty((3, 3))
        for i in range(3):
            e = np.zeros(3)
            e[i] = FD_EPS
            D[:, i] = (section_map(w + e) - section_map(w - e)) / (2.0 * FD_EPS)
        w = w - np.linalg.solve(D - np.eye(3), r)
    y = state(w)
    return y, float(np.max(np.abs(ref_step(y)[0] - y)))


def ref_fd_jacobian(y: np.ndarray) -> np.ndarray:
    """Central-difference Jacobian of the full-state reference Poincare map (4 x 4)."""
    J = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = FD_EPS
        J[:, j] = (ref_step(y + e)[0] - ref_step(y - e)[0]) / (2.0 * FD_EPS)
    return J


def to_ours(y: np.ndarray) -> np.ndarray:
    """(theta_ns, theta_s, rates) -> compass.toml's (th1, th2, dth1, dth2)."""
    tns, ts, dns, ds = y
    return np.array([ts + PHI, tns - ts, ds, dns - ds])


#: The affine map to_ours as x = A y + c (for the similarity of the Jacobians).
A_MAP = np.array([[0, 1, 0, 0], [1, -1, 0, 0], [0, 0, 0, 1], [0, 0, 1, -1]], dtype=float)


# ---------------------------------------------------------------- the two gaits
#: Rough starting guesses (not literature values). Ours: (th1, th2, dth1, dth2), projected
#: onto the section by fixed_point; reference: (theta_s, theta_ns', theta_s').
GAITS = {
    "stable": ((0.27, -0.54, -1.1, 0.7), (0.22, -0.4, -1.1)),
    "unstable-short-step": ((0.25, -0.5, -1.2, 0.5), (0.2, -0.7, -1.2)),
}


@pytest.fixture(scope="module", params=list(GAITS))
def gait(request: pytest.FixtureRequest) -> tuple[str, FixedPoint, np.ndarray, float, float]:
    ours_guess, ref_guess = GAITS[request.param]
    ours = fixed_point(
        model, None, model.domains[0], np.array(ours_guess), eps=FD_EPS, rtol=RTOL, atol=ATOL
    )
    y_ref, ref_residual = ref_fixed_point(ref_guess)
    return request.param, ours, y_ref, ref_residual, ref_step(y_ref)[1]


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance from an eigenvalue of one set to the nearest of the other."""
    return max(
        max(np.min(np.abs(b - x)) for x in a),
        max(np.min(np.abs(a - x)) for x in b),
    )


def test_newton_residual(gait: tuple[str, FixedPoint, np.ndarray, float, float]) -> None:
    _, ours, _, ref_residual, _ = gait
    assert ours.residual <= NEWTON_RESIDUAL, ours.residuals
    assert ref_residual <= NEWTON_RESIDUAL
    # the fixed point lies on the post-impact surface (new swing foot on the ground)
    assert abs(model.guard("stance", ours.x)[0]) <= NEWTON_RESIDUAL


def test_fixed_point_matches_reference(
    gait: tuple[str, FixedPoint, np.ndarray, float, float],
) -> None:
    _, ours, y_ref, _, ref_period = gait
    np.testing.assert_allclose(ours.x, to_ours(y_ref), rtol=0, atol=FIXED_POINT_ATOL)
    assert abs(ours.period - ref_period) <= PERIOD_ATOL


def test_eigenvalues_match_reference(
    gait: tuple[str, FixedPoint, np.ndarray, float, float],
) -> None:
    name, ours, y_ref, _, _ = gait
    J_ref = ref_fd_jacobian(y_ref)
    lam_ref = np.linalg.eigvals(J_ref)
    assert _match(ours.eigenvalues, lam_ref) <= EIGENVALUE_ATOL, (ours.eigenvalues, lam_ref)
    # one eigenvalue ~0 (section constraint); the others are the section map's
    assert abs(ours.eigenvalues[-1]) <= ZERO_EIGENVALUE_ATOL
    assert np.min(np.abs(lam_ref)) <= ZERO_EIGENVALUE_ATOL
    assert _match(ours.eigenvalues[:-1], ours.reduced_eigenvalues) <= EIGENVALUE_ATOL
    # the Jacobians themselves are similar through the coordinate map
    J_ref_ours = A_MAP @ J_ref @ np.linalg.inv(A_MAP)
    scale = np.max(np.abs(J_ref_ours))
    np.testing.assert_allclose(ours.jacobian, J_ref_ours, rtol=0, atol=EIGENVALUE_ATOL * scale)
    rho = float(np.max(np.abs(ours.reduced_eigenvalues)))
    if name == "stable":
        assert ours.stable and rho < 1.0  # Goswami et al.: stable period-one gait at 3 deg
    else:
        assert not ours.stable and rho > 1.0
