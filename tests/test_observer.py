"""Observer-based output feedback on fivelink: the estimation error converges."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from synth.control.observer import (
    IMU_BODIES,
    PAPER_VELOCITY_ERROR,
    MeasurementModel,
    high_gain_directions,
    high_gain_L0,
    high_gain_observer,
    velocity_error_start,
)
from synth.errors import InvalidInput
from synth.gaits.orbit import load_orbit
from synth.sim.hybrid import simulate
from tests.tolerances import FD_RTOL, FD_STEP, HIGH_GAIN_ATOL, VELOCITY_START_RTOL

#: Bandwidth of the high-gain observer (rad/s): the error dynamics linearize to
#: e_q' = e_v - 2 w e_q, e_v' = -w^2 e_q + O(|df/dx| e) with a double pole at -w, far
#: faster than the walking dynamics (|df/dx| ~ 10 1/s), hence stable.
BANDWIDTH = 40.0
#: Initial velocity-estimate error (fraction of the true velocity).
VELOCITY_ERROR = 0.2
#: Required reduction of max |x - x_hat| over two steps (~1.06 s at rate ~w): the
#: double pole alone gives ~exp(-40 s^-1 * 1 s) ~ 1e-17; 1e-8 leaves room for the
#: transients and the impacts.
REDUCTION = 1e-8


def test_high_gain_observer_error_converges() -> None:
    model = importlib.import_module("generated.fivelink").model
    orbit = load_orbit(model)
    measurement = MeasurementModel(model.bodies, ("pitch",))
    # Absolute link angles are linear in q for a planar chain: C is square, invertible.
    observer = high_gain_observer(orbit.controller, measurement, orbit.x0[: model.n_q], BANDWIDTH)
    assert observer.gains.eta("stance").size == model.n_x * measurement.size + 1
    x0 = orbit.x0
    x_hat0 = velocity_error_start(x0, VELOCITY_ERROR)
    sim = simulate(model, observer, "stance", np.concatenate([x0, x_hat0]), steps=2)
    errors = []
    for rec in sim.steps:
        for t in np.linspace(rec.t_start, rec.t_impact, 8):
            xa = rec.trajectory(t)
            errors.append(np.max(np.abs(xa[: model.n_x] - xa[model.n_x :])))
    assert errors[0] > 0.05
    assert errors[-1] < REDUCTION * errors[0], errors
    # Decays step over step (sampled), through the impact resets too.
    assert all(b < a for a, b in zip(errors[1:-1:4], errors[5::4], strict=False))
    # The observer is reset at the impacts with the plant: x_hat+ = Delta(x_hat-).
    assert np.max(np.abs(sim.x[: model.n_x] - sim.x[model.n_x :])) < REDUCTION * errors[0]


def test_biped3d_imu_measurements() -> None:
    """15 IMU angles (yaw, roll, pitch of torso, femurs, tibias): eta has 271 entries;
    without yaw 10 angles, and then the measurement does not depend on the yaw qz."""
    model = importlib.import_module("generated.biped3d").model
    full = MeasurementModel(IMU_BODIES)
    no_yaw = MeasurementModel(IMU_BODIES, ("roll", "pitch"))
    assert full.size == 15 and no_yaw.size == 10
    # eta = (vec L0, eps) of the observer built on these measurements: 271 (paper sec. 6.4)
    orbit = load_orbit(model)
    seed = high_gain_observer(orbit.controller, full, orbit.x0[: model.n_q], BANDWIDTH)
    assert seed.gains.eta(orbit.domain).shape == (271,)
    assert seed.gains.L0[orbit.domain].shape == (model.n_x, 15)
    rng = np.random.default_rng(4)
    for meas, yaw_free in ((full, False), (no_yaw, True)):
        J = meas.directions(model, rng.uniform(-0.3, 0.3, model.n_q))
        dz = np.abs(J[:, model.coordinates.index("qz")]).max()
        assert (dz == 0.0) if yaw_free else (dz > 0.5)


def test_yaw_rate_is_the_world_z_angular_rate() -> None:
    """A gyro's world-z rate: ``omega_z = (dR/dt R^T)[1, 0]`` of every IMU body equals a
    central difference of the rotations along ``dq`` at seeded states, is linear in
    ``dq`` (its direction row ``dh/d(dq)`` reproduces it) and does not change when the
    whole robot turns about the vertical (the yaw ``qz`` shifted)."""
    model = importlib.import_module("generated.biped3d").model
    gyro = MeasurementModel(IMU_BODIES, ("roll", "yaw_rate"))
    assert gyro.rate_channels == (False, True) * len(IMU_BODIES)
    h = gyro.function(model)
    rng = np.random.default_rng(7)
    yaw = model.coordinates.index("qz")
    for _ in range(4):
        q, dq = rng.uniform(-0.4, 0.4, model.n_q), rng.uniform(-2.0, 2.0, model.n_q)
        rates = np.asarray(h(np.concatenate([q, dq]))).ravel()[1::2]
        up, down = model.body_rotations(q + FD_STEP * dq), model.body_rotations(q - FD_STEP * dq)
        R = model.body_rotations(q)
        fd = [((up[b] - down[b]) / (2 * FD_STEP) @ R[b].T)[1, 0] for b in IMU_BODIES]
        np.testing.assert_allclose(rates, fd, rtol=FD_RTOL, atol=FD_RTOL * np.max(np.abs(fd)))
        rows = gyro.directions(model, q)[1::2]
        np.testing.assert_allclose(rows @ dq, rates, rtol=FD_RTOL, atol=0)
        turned = q.copy()
        turned[yaw] += 1.3
        again = np.asarray(h(np.concatenate([turned, dq]))).ravel()[1::2]
        np.testing.assert_allclose(again, rates, rtol=FD_RTOL, atol=0)
    with pytest.raises(InvalidInput, match="measurement components"):
        MeasurementModel(IMU_BODIES, ("yaw", "spin"))


@pytest.mark.parametrize(
    ("fraction", "factor"), [(-PAPER_VELOCITY_ERROR, 0.1), (PAPER_VELOCITY_ERROR, 1.9)]
)
def test_velocity_error_start_both_directions(fraction: float, factor: float) -> None:
    """x_hat = (q, (1 + fraction) v): 0.1 v below the true velocities, 1.9 v above."""
    x = np.array([0.3, -0.2, 0.1, 1.5, -2.0, 0.25])
    before = x.copy()
    x_hat = velocity_error_start(x, fraction)
    np.testing.assert_array_equal(x, before)  # not changed in place
    np.testing.assert_array_equal(x_hat[:3], x[:3])  # positions exact
    np.testing.assert_allclose(x_hat[3:], factor * x[3:], rtol=VELOCITY_START_RTOL, atol=0)
    np.testing.assert_allclose(
        np.abs(x_hat - x)[3:], 0.9 * np.abs(x[3:]), rtol=VELOCITY_START_RTOL, atol=0
    )


def test_high_gain_L0_and_the_observer_refusing_unobservable_measurements() -> None:
    """L0 = [2 w C+; w^2 C+]: with C invertible, C L0 rows are 2 w I and w^2 I."""
    model = importlib.import_module("generated.fivelink").model
    orbit = load_orbit(model)
    q = orbit.x0[: model.n_q]
    measurement = MeasurementModel(model.bodies, ("pitch",))
    C = measurement.directions(model, q)
    L0 = high_gain_L0(C, BANDWIDTH)
    n = model.n_q
    np.testing.assert_allclose(L0[:n] @ C, 2 * BANDWIDTH * np.eye(n), atol=HIGH_GAIN_ATOL)
    np.testing.assert_allclose(L0[n:] @ C, BANDWIDTH**2 * np.eye(n), atol=HIGH_GAIN_ATOL)
    observer = high_gain_observer(orbit.controller, measurement, q, BANDWIDTH)
    for domain in model.domains:
        np.testing.assert_array_equal(observer.gains.L0[domain], L0)
    torso_only = MeasurementModel(("torso",), ("pitch",))
    with pytest.raises(InvalidInput, match="do not determine q"):
        high_gain_observer(orbit.controller, torso_only, q, BANDWIDTH)


def test_high_gain_directions_span_the_per_channel_family() -> None:
    """d L0 / d(a, b) of L0 = [C+ diag(a); C+ diag(b)]; the seed is a = 2 w 1, b = w^2 1."""
    model = importlib.import_module("generated.fivelink").model
    q = load_orbit(model).x0[: model.n_q]
    C = MeasurementModel(model.bodies, ("pitch",)).directions(model, q)
    zeta = C.shape[0]
    D = high_gain_directions(C, model.n_x)
    assert D.shape == (2 * zeta, model.n_x, zeta)
    weights = np.concatenate([np.full(zeta, 2 * BANDWIDTH), np.full(zeta, BANDWIDTH**2)])
    np.testing.assert_allclose(
        np.tensordot(weights, D, 1), high_gain_L0(C, BANDWIDTH), atol=HIGH_GAIN_ATOL
    )
    a, b = np.random.default_rng(0).uniform(1.0, 50.0, (2, zeta))
    Cp = np.linalg.pinv(C)
    np.testing.assert_allclose(
        np.tensordot(np.concatenate([a, b]), D, 1),
        np.vstack([Cp * a, Cp * b]),  # column c scaled by a_c, b_c
        atol=HIGH_GAIN_ATOL,
    )
    # each channel's correction stays its own: column c of L0 moves with (a_c, b_c) only
    assert np.count_nonzero(np.any(D != 0.0, axis=1), axis=1).tolist() == [1] * (2 * zeta)
    with pytest.raises(InvalidInput, match="n_x 7 != 2 n_q"):
        high_gain_directions(C, 7)


@pytest.mark.parametrize("gyro", [False, True])
def test_high_gain_family_corrects_the_yaw_rate_no_angle_sees(gyro: bool) -> None:
    """Without yaw angles no angle measures qz, so the family adds velocity corrections
    along qz (N = e_qz, its sign free) from every channel, a gyro's too; its seed is a
    point of the family: angles [2 w C+; w^2 C+], a rate [0; w C+]."""
    model = importlib.import_module("generated.biped3d").model
    components = ("roll", "pitch", "yaw_rate") if gyro else ("roll", "pitch")
    measurement = MeasurementModel(IMU_BODIES, components)
    C = measurement.directions(model, load_orbit(model).x0[: model.n_q])
    rates = measurement.rate_channels
    zeta, n = C.shape[0], model.n_q
    D = high_gain_directions(C, model.n_x, rates)
    assert D.shape == (3 * zeta, model.n_x, zeta)
    yaw = model.coordinates.index("qz")
    for c in range(zeta):
        column = D[2 * zeta + c, :, c]
        assert abs(column[n + yaw]) == pytest.approx(1.0, abs=HIGH_GAIN_ATOL)
        assert np.count_nonzero(np.abs(column) > HIGH_GAIN_ATOL) == 1
    rate = np.asarray(rates)
    weights = np.concatenate([np.where(rate, 0.0, 2 * BANDWIDTH),
                              np.where(rate, BANDWIDTH, BANDWIDTH**2), np.zeros(zeta)])  # fmt: skip
    np.testing.assert_allclose(
        np.tensordot(weights, D, 1), high_gain_L0(C, BANDWIDTH, rates), atol=HIGH_GAIN_ATOL
    )
