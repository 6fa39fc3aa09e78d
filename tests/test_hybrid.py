"""The event-driven hybrid simulator (synth.sim.hybrid) on the passive compass.

Event location, the three one-line errors (GuardNotReached, FootScuff, ContactInfeasible),
and the sanity of the step records. The compass states below are in compass.toml's
coordinates x = (th1, th2, dth1, dth2) (slope frame, rad, rad/s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp

from generated.compass import model
from generated.fivelink import model as fivelink_model
from synth.errors import (
    ContactInfeasible,
    FootScuff,
    GuardNotReached,
    HybridSimulationError,
    InvalidInput,
)
from synth.gaits.orbit import load_orbit
from synth.sim.disturbance import Disturbance
from synth.sim.hybrid import contact_sample_times, simulate, simulate_steps, swing_foot_ahead
from synth.sim.records import Simulation

# ---------------------------------------------------------------- tolerances (why)
#: Impact times from different integrator grids (issue target): each is located to 1e-13 s
#: by brentq on its own dense output; they differ by the integration error (~1e-13 s
#: measured) only.
EVENT_TIME_ATOL = 1e-10
#: Swing-foot height at the located impact (issue target), m: |sigma| ~ 0.9 m/s times a
#: 1e-13 s location error is ~1e-13 m.
GUARD_ATOL = 1e-10
#: Dense trajectory vs the recorded states: the same interpolant, round-off only.
TRAJECTORY_ATOL = 1e-12
#: Normal force at a located loss of contact (N): brentq to 1e-13 s on a force varying by
#: ~100 N/s.
FORCE_ZERO_ATOL = 1e-6
#: Equilibrium check of the standing state: accelerations are round-off (~1e-16 rad/s^2).
EQUILIBRIUM_ATOL = 1e-12

SLOPE = math.radians(3.0)
#: Post-impact state of the stable 3 deg passive gait (test_compass_gait finds it to
#: 1e-13; rounded here to 12 digits, so it repeats to ~1e-11 per step).
X_GAIT = np.array([0.271028680499, -0.542057360998, -1.092383589884, 0.715009640976])
#: Its step time (s) and pre-impact swing-foot velocity (m/s), from the same computation.
GAIT_PERIOD = 0.73434639116
GAIT_SIGMA_MINUS = -0.88345


@pytest.fixture(scope="module")
def gait() -> Simulation:
    return simulate(model, None, "stance", X_GAIT, steps=3)


def _one_line(err: HybridSimulationError) -> str:
    text = str(err)
    assert "\n" not in text
    assert text.startswith("compass: domain 'stance', t = ")
    return text


# ---------------------------------------------------------------- event location
def test_event_location_independent_of_integrator_grid() -> None:
    times = []
    for t_max_step, sample_dt in ((0.01, 2e-3), (0.002, None), (np.inf, 1e-3)):
        sim = simulate(model, None, "stance", X_GAIT, t_max_step=t_max_step, sample_dt=sample_dt)
        rec = sim.steps[0]
        s, sigma = model.guard("stance", rec.x_minus)
        assert abs(s) <= GUARD_ATOL
        assert sigma < 0 and sigma == rec.sigma_minus
        times.append(rec.t_impact)
    assert max(times) - min(times) <= EVENT_TIME_ATOL, times
    assert abs(times[0] - GAIT_PERIOD) <= 1e-9


def test_contact_samples_are_the_mesh_and_the_grid_inside_long_steps() -> None:
    """No gap between contact samples exceeds sample_dt; grid samples fall only in the
    mesh intervals longer than sample_dt, and every mesh time inside [a, b] is one."""
    dt = 2e-3
    # steps of 0.5, 5, 1.5 and 6.3 ms from t0 = 0.1 s; the window [a, b] starts inside
    mesh = 0.1 + np.cumsum([0.0, 5e-4, 5e-3, 1.5e-3, 6.3e-3])
    a, b = 0.1002, float(mesh[-1])
    times = contact_sample_times(mesh, a, b, 0.1, dt)
    assert times[0] == a and times[-1] == b and np.all(np.diff(times) > 0)
    assert np.diff(times).max() <= dt * (1 + 1e-12)
    assert set(mesh[mesh >= a]) <= set(times)
    grid = set(times) - set(mesh) - {a, b}
    long_steps = [(lo, hi) for lo, hi in zip(mesh[:-1], mesh[1:], strict=True) if hi - lo > dt]
    assert grid and all(any(lo < t < hi for lo, hi in long_steps) for t in grid)
    assert_allclose(sorted(grid), 0.1 + dt * np.array([1, 2, 4, 5, 6]), rtol=0, atol=1e-15)
    bare = contact_sample_times(mesh, a, b, 0.1, None)
    assert_array_equal(bare, np.unique(np.concatenate([mesh[mesh >= a], [a]])))


def test_impact_time_independent_of_start_time() -> None:
    a = simulate(model, None, "stance", X_GAIT).steps[0]
    b = simulate(model, None, "stance", X_GAIT, t0=10.0).steps[0]
    assert b.t_start == 10.0
    assert abs((b.t_impact - 10.0) - a.t_impact) <= EVENT_TIME_ATOL


# ---------------------------------------------------------------- records
def test_records_are_consistent(gait: Simulation) -> None:
    steps = gait.steps
    assert len(steps) == 3
    for i, rec in enumerate(steps):
        assert rec.domain == rec.next_domain == "stance"
        assert abs(rec.duration - GAIT_PERIOD) <= 1e-8
        # impact: on the guard, moving down, ahead of the stance foot, rigid-impact map
        assert abs(model.guard("stance", rec.x_minus)[0]) <= GUARD_ATOL
        assert rec.sigma_minus == pytest.approx(GAIT_SIGMA_MINUS, abs=1e-4)
        assert swing_foot_ahead(model, "stance", rec.x_minus) > 0.5
        x_plus, impulse = model.impact("stance", rec.x_minus)
        np.testing.assert_array_equal(rec.x_plus, x_plus)
        np.testing.assert_array_equal(rec.impulse, impulse)
        # contact: the ground pushes (translation axes (y, z): z is the normal)
        assert rec.impulse[1] > 0
        assert rec.min_normal_force > 100.0  # of ~196 N weight
        assert 0 < rec.max_friction_ratio < 0.3
        # the compass' mid-stance scuff (legs together: s = 0), a few mm below ground
        assert -0.01 < rec.min_clearance < 0
        assert len(rec.ground_crossings) >= 2
        # continuity of the dense trajectory and of the step chain
        traj = rec.trajectory
        np.testing.assert_allclose(traj(rec.t_start), rec.x_start, atol=TRAJECTORY_ATOL)
        np.testing.assert_allclose(traj(rec.t_impact), rec.x_minus, atol=TRAJECTORY_ATOL)
        assert traj(np.linspace(rec.t_start, rec.t_impact, 7)).shape == (4, 7)
        if i:
            assert rec.t_start == steps[i - 1].t_impact
            np.testing.assert_array_equal(rec.x_start, steps[i - 1].x_plus)
    # a period-one gait: each post-impact state repeats
    for rec in steps:
        np.testing.assert_allclose(rec.x_plus, X_GAIT, atol=1e-9)
    t, x, idx = gait.sample(0.01)
    assert x.shape == (t.size, 4) and idx.max() == 2 and np.all(np.diff(t) >= 0)


def test_closed_loop_control_is_called_with_absolute_time() -> None:
    calls: list[tuple[str, float]] = []

    def zero_torque(domain: str, t: float, x: np.ndarray) -> np.ndarray:
        calls.append((domain, t))
        return np.zeros(model.n_u)

    open_loop = simulate(model, None, "stance", X_GAIT, t0=5.0).steps[0]
    closed = simulate(model, None, "stance", X_GAIT, t0=5.0, control=zero_torque).steps[0]
    assert closed.t_impact == open_loop.t_impact
    assert {d for d, _ in calls} == {"stance"}
    assert 5.0 <= min(t for _, t in calls) and max(t for _, t in calls) <= closed.t_impact + 0.01


def test_simulate_steps_is_simulate_one_step_at_a_time(gait: Simulation) -> None:
    """The step-by-step walk yields simulate's records; pushes see each step's start."""
    calls: list[tuple[int, float]] = []

    def no_push(k: int, t_start: float) -> list[Disturbance]:
        calls.append((k, t_start))
        return []

    records = list(simulate_steps(model, None, "stance", X_GAIT, steps=3, pushes=no_push))
    assert len(records) == 3
    for rec, ref in zip(records, gait.steps, strict=True):
        assert rec.t_impact == pytest.approx(ref.t_impact, abs=EVENT_TIME_ATOL)
        np.testing.assert_allclose(rec.x_plus, ref.x_plus, atol=1e-9)
    assert [k for k, _ in calls] == [1, 2, 3]
    assert [t for _, t in calls] == [0.0, records[0].t_impact, records[1].t_impact]

    # a fall raises from the iteration after the steps before it were yielded: a 400 N
    # backward shove in step 2 lifts the stance foot (normal force negative at ~0.86 s)
    def shove(k: int, t_start: float) -> list[Disturbance]:
        return [Disturbance((0.0, -400.0, 0.0), t_start, t_start + 0.2)] if k == 2 else []

    walked = []
    with pytest.raises(ContactInfeasible, match="normal force becomes negative"):
        for rec in simulate_steps(model, None, "stance", X_GAIT, steps=3, pushes=shove):
            walked.append(rec)
    assert len(walked) == 1
    with pytest.raises(InvalidInput, match="steps must be >= 1"):
        simulate_steps(model, None, "stance", X_GAIT, steps=0)  # at the call, not on first use


# ---------------------------------------------------------------- GuardNotReached
def test_guard_not_reached_standing() -> None:
    # Standing with both legs along the true vertical (th1 = slope, th2 = 0) and at rest
    # is an equilibrium: the swing foot stays on the stance foot, never ahead of it.
    x_stand = np.array([SLOPE, 0.0, 0.0, 0.0])
    assert np.max(np.abs(model.dynamics("stance", x_stand))) <= EQUILIBRIUM_ATOL
    with pytest.raises(GuardNotReached) as info:
        simulate(model, None, "stance", x_stand, max_step_time=0.3)
    text = _one_line(info.value)
    assert info.value.t == pytest.approx(0.3) and "max_step_time = 0.3 s" in text


def test_guard_not_reached_short_limit() -> None:
    # The gait's step takes 0.73 s; with a 0.2 s limit the foot is still in the air.
    with pytest.raises(GuardNotReached) as info:
        simulate(model, None, "stance", X_GAIT, max_step_time=0.2)
    _one_line(info.value)


# ---------------------------------------------------------------- FootScuff
def test_foot_scuff_tangential_touch() -> None:
    # Build a tangential touch: a state with the swing foot on the ground 0.2 m ahead
    # (th2 = -2 th1), not moving normal to it (sigma = 0: dth2 = -2 dth1) and accelerating
    # upward -- on a steep uphill slope with the stance leg rotating fast -- integrated
    # 0.05 s backward. Forward from there, the foot comes down to s = 0 and lifts again.
    p = -0.6
    x_touch = np.array([-0.1, 0.2, 2.25, -4.5])
    assert model.guard("stance", x_touch) == pytest.approx((0.0, 0.0), abs=1e-15)
    back = solve_ivp(
        lambda t, x: model.dynamics("stance", x, p=p),
        (0.0, -0.05),
        x_touch,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    x0 = back.y[:, -1]
    assert model.guard("stance", x0)[0] > 0 and swing_foot_ahead(model, "stance", x0) > 0.3
    with pytest.raises(FootScuff) as info:
        simulate(model, None, "stance", x0, p=p)
    assert info.value.t == pytest.approx(0.05, abs=1e-6)
    assert "tangentially" in _one_line(info.value)


def test_foot_scuff_slow_touchdown() -> None:
    # The gait lands at sigma = -0.88 m/s; demanding a faster touchdown makes it a graze.
    with pytest.raises(FootScuff) as info:
        simulate(model, None, "stance", X_GAIT, min_impact_speed=1.0)
    assert info.value.t == pytest.approx(GAIT_PERIOD, abs=1e-9)
    assert "sigma" in _one_line(info.value)


# ---------------------------------------------------------------- ContactInfeasible
def test_contact_infeasible_at_start() -> None:
    # Legs upright and rotating at 6 rad/s: the centripetal pull on 15 kg at ~1 m
    # (~540 N) exceeds the weight (196 N), so the foot would have to be held down.
    with pytest.raises(ContactInfeasible) as info:
        simulate(model, None, "stance", np.array([SLOPE, 0.0, -6.0, 0.0]))
    assert info.value.t == 0.0
    assert "normal force" in _one_line(info.value)


def test_contact_infeasible_located_in_time() -> None:
    # Falling forward fast, the stance foot unloads during the step; the loss of contact
    # is located on the dense output where the normal force crosses zero.
    x0 = np.array([0.15, -0.3, -2.5, 1.0])
    assert model.grf("stance", x0)[2] > 0
    with pytest.raises(ContactInfeasible) as info:
        simulate(model, None, "stance", x0)
    err = info.value
    assert 0.1 < err.t < 0.5
    assert abs(model.grf("stance", err.x)[2]) <= FORCE_ZERO_ATOL
    _one_line(err)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the planted blow-up overflows
def test_contact_loss_before_an_integrator_failure_is_the_reported_failure() -> None:
    # The contact is checked once a segment is integrated; a field that blows up 50 ms
    # after the stance foot unloads makes the segment fail. The loss of contact, which
    # came first, is the failure reported, where the clean run locates it.
    x0 = np.array([0.15, -0.3, -2.5, 1.0])
    with pytest.raises(ContactInfeasible) as clean:
        simulate(model, None, "stance", x0)

    def blowing_up(t_blow: float):
        def field(domain: str, t: float, x: np.ndarray) -> np.ndarray:
            dx = np.asarray(model.dynamics(domain, x), dtype=float).ravel()
            return dx + (1e7 * (t - t_blow) * x**3 if t > t_blow else 0.0)

        return field

    with pytest.raises(ContactInfeasible) as info:
        simulate(model, None, "stance", x0, vector_field=blowing_up(clean.value.t + 0.05))
    assert info.value.t == pytest.approx(clean.value.t, abs=EVENT_TIME_ATOL)
    assert "normal force" in _one_line(info.value)
    # without the loss of contact the same blow-up is the integrator's failure
    with pytest.raises(HybridSimulationError, match="integrator") as failed:
        simulate(model, None, "stance", X_GAIT, vector_field=blowing_up(0.3))
    assert failed.value.t > 0.3


def test_contact_infeasible_friction() -> None:
    with pytest.raises(ContactInfeasible) as info:
        simulate(model, None, "stance", X_GAIT, mu=0.1)
    assert "friction" in _one_line(info.value)
    rec = simulate(model, None, "stance", X_GAIT, mu=0.3).steps[0]  # max |F_t|/F_n is 0.27
    assert rec.max_friction_ratio < 0.3


def test_impact_region_excludes_mid_stance_scuff() -> None:
    # Without the impact region (swing foot ahead), the compass' mid-stance dip below
    # the ground is taken for an impact -- with the feet nearly together, the ground
    # would have to pull: the rule is what makes the passive gait simulable.
    with pytest.raises(ContactInfeasible) as info:
        simulate(model, None, "stance", X_GAIT, min_step_length=None)
    assert info.value.t < 0.5 * GAIT_PERIOD
    assert "impulse" in _one_line(info.value)


def test_a_controller_of_another_model_is_one_line() -> None:
    orbit = load_orbit(fivelink_model)
    with pytest.raises(InvalidInput, match=r"compass: the controller is for model fivelink") as exc:
        simulate(model, orbit.controller, "stance", np.zeros(model.n_x))
    assert "\n" not in str(exc.value)
