"""External pushes do the work the force does: d(T + V)/dt = F . v_point."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp

from synth.errors import InvalidInput
from synth.sim.disturbance import (
    Disturbance,
    point_jacobian,
    push_acceleration,
    push_forces,
    push_points,
)
from synth.sim.hybrid import simulate

#: Work-energy balance over the push window, relative to the work done; the
#: trajectory is integrated at 1e-12 and the work by Simpson's rule on 2001 samples
#: (quadrature error ~1e-12 of the work for this smooth integrand).
WORK_RTOL = 1e-8


def _pushed_field(model, disturbances):
    """The passive compass field plus the pushes, as the simulator adds them."""
    points = push_points(disturbances)

    def field(domain, t, x):
        dx = np.array(model.dynamics(domain, x), dtype=float)
        forces = push_forces(disturbances, points, t)
        if np.any(forces):
            dx[2:] += push_acceleration(model, domain, x[:2], points, forces)
        return dx

    return field


@pytest.mark.parametrize("point", ["com", "hip"])
def test_push_work_equals_energy_change(point: str) -> None:
    model = importlib.import_module("generated.compass").model
    push = Disturbance(force=(0.0, 8.0, -3.0), t_start=0.0, t_end=0.25, point=point)
    field = _pushed_field(model, [push])
    x0 = np.array([0.27, -0.54, -1.09, 0.72])
    t = np.linspace(0.0, 0.2, 2001)
    sol = solve_ivp(
        lambda tt, x: field("stance", tt, x),
        (0.0, 0.2),
        x0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=t,
    )
    energy = np.array([sum(model.energy("stance", x)) for x in sol.y.T])
    J = point_jacobian(model, "stance", point)
    power = [np.asarray(push.force) @ (np.asarray(J(x[:2])) @ x[2:]) for x in sol.y.T]
    work = simpson(power, x=t)
    assert abs(work) > 0.1  # the push did real work (J)
    assert energy[-1] - energy[0] == pytest.approx(work, rel=WORK_RTOL)


def test_no_push_outside_window() -> None:
    model = importlib.import_module("generated.compass").model
    push = Disturbance(force=(0.0, 50.0, 0.0), t_start=1.0, t_end=2.0)
    field = _pushed_field(model, [push])
    x = np.array([0.27, -0.54, -1.09, 0.72])
    assert np.array_equal(field("stance", 0.5, x), model.dynamics("stance", x))
    # inside the window the push adds exactly (0, M^-1 J^T F), computed independently
    J = np.asarray(point_jacobian(model, "stance", "com")(x[:2]))
    extra = np.concatenate(
        [np.zeros(2), np.linalg.solve(model.M("stance", x[:2]), J.T @ push.force)]
    )
    assert np.linalg.norm(extra) > 1.0  # a 50 N push is felt (rad/s^2)
    np.testing.assert_allclose(
        field("stance", 1.5, x), model.dynamics("stance", x) + extra, rtol=1e-14, atol=1e-12
    )


def test_unknown_point_is_one_line() -> None:
    model = importlib.import_module("generated.compass").model
    with pytest.raises(InvalidInput, match="unknown disturbance point 'toe'") as err:
        simulate(
            model,
            None,
            "stance",
            np.array([0.27, -0.54, -1.09, 0.72]),
            disturbances=[Disturbance((1.0, 0.0, 0.0), 0.0, 1.0, point="toe")],
        )
    assert "\n" not in str(err.value)
