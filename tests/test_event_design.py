"""The stride-level layer designed on an orbit: certificate, stored record, both routes,
the bound along nonlinear runs, and Theorem 1's block structure with the observer."""

from __future__ import annotations

import functools
import importlib
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from synth.control.observer import MeasurementModel, high_gain_observer
from synth.design.event import EventDesign, design_event_layer, stride_map
from synth.design.options import EventOptions
from synth.gaits.orbit import load_orbit
from synth.sim.hybrid import simulate_steps
from synth.spectra import spectral_radius
from synth.synthesis.periodic import check_periodic
from tests.tolerances import EVENT_ROUNDOFF_RTOL, FD_RTOL, INTEGRATOR_TOL

#: Routes: DOP853 at 1e-12 on both, the states differ by the integration error
#: amplified over a step (as tests/test_stepper.py's STATE_RTOL).
ROUTE_STATE_RTOL = 1e-9
#: Central-difference step of the augmented stride map (rad, rad/s): the map's
#: curvature ~1e2 gives truncation ~1e-8, round-off 1e-12 / 1e-5 ~ 1e-7.
AUGMENTED_FD_STEP = 1e-5


def _model(name: str) -> Any:
    return importlib.import_module(f"generated.{name}").model


@functools.cache
def _fivelink_design() -> tuple[Any, Any, EventDesign]:
    model = _model("fivelink")
    orbit = load_orbit(model)
    return model, orbit, design_event_layer(orbit, orbit.controller, EventOptions(beta_max=0.02))


def test_certificate_is_stored_whole_and_rechecks() -> None:
    _, _, design = _fivelink_design()
    K = tuple(design.update.gains[d] for d in design.update.basis.cycle)
    check = check_periodic(design.A, design.B, K, design.W, design.rate, design.kappa)
    M = stride_map(design.A, design.B, K)
    assert spectral_radius(M) == pytest.approx(design.spectral_radius, rel=EVENT_ROUNDOFF_RTOL)
    assert design.spectral_radius <= design.certified_rate * (1 + EVENT_ROUNDOFF_RTOL)
    assert check.lmi_margin >= 0.0
    assert design.transient_bound <= np.sqrt(design.w_condition) * (1 + EVENT_ROUNDOFF_RTOL)
    # the region: on the ball of this radius the linear law keeps every |beta_i| <= beta_max
    for d, k in zip(design.update.basis.cycle, K, strict=True):
        row_norm = np.linalg.norm(k, axis=1).max()
        assert design.radius * row_norm <= design.update.beta_max * (1 + EVENT_ROUNDOFF_RTOL), d


def test_event_design_round_trips_through_json() -> None:
    model, _, design = _fivelink_design()
    back = EventDesign.from_json(model, design.to_json())
    assert back.to_json() == design.to_json()
    for a, b in zip(back.A + back.B + back.W, design.A + design.B + design.W, strict=True):
        assert_array_equal(a, b)


def test_both_routes_run_the_same_corrected_steps() -> None:
    model, orbit, design = _fivelink_design()
    x0 = orbit.x0.copy()
    x0[model.n_q :] *= 1.05
    runs = [
        list(
            simulate_steps(
                model,
                orbit.controller,
                orbit.domain,
                x0,
                steps=4,
                update=design.update,
                integrator=route,
                rtol=INTEGRATOR_TOL,
                atol=INTEGRATOR_TOL,
            )  # fmt: skip
        )
        for route in ("scipy", "compiled")
    ]
    beta_scale = max(float(np.abs(r.beta).max()) for r in runs[0] if r.beta is not None)
    assert beta_scale > 0.0
    for a, b in zip(*runs, strict=True):
        assert a.beta is not None and b.beta is not None
        # beta = K (x - x*): the states' difference carried by K
        assert_allclose(a.beta, b.beta, rtol=0, atol=ROUTE_STATE_RTOL * beta_scale)
        scale = np.abs(a.x_plus).max()
        assert_allclose(a.x_plus, b.x_plus, rtol=0, atol=ROUTE_STATE_RTOL * scale)


def test_corrections_stay_within_their_bound_along_a_large_perturbation() -> None:
    model, orbit, design = _fivelink_design()
    beta_max = design.update.beta_max
    x0 = orbit.x0.copy()
    x0[model.n_q :] *= 1.15  # far outside the certified region: the scaling is active
    records = list(
        simulate_steps(model, orbit.controller, orbit.domain, x0, steps=8, update=design.update)
    )
    peaks = [float(np.abs(r.beta).max()) for r in records if r.beta is not None]
    assert len(peaks) == 8
    assert max(peaks) <= beta_max * (1 + EVENT_ROUNDOFF_RTOL)
    first = records[0]
    linear = design.update.gain(first.domain) @ (x0 - design.update.starts[first.domain])
    assert np.max(np.abs(linear)) > 2 * peaks[0]  # outside the region: it was scaled (~6x)
    cosine = linear @ first.beta / (np.linalg.norm(linear) * np.linalg.norm(first.beta))
    assert cosine == pytest.approx(1.0, abs=EVENT_ROUNDOFF_RTOL)  # along the law's direction
    assert peaks[-1] < peaks[0]  # and the walk converges back into the linear region


def test_output_feedback_keeps_theorem_1_block_structure() -> None:
    """beta from the estimate: the augmented stride map in (x, e) is block upper
    triangular (the error does not see the plant), its x block A + B K, its e block the
    observer's A22 (central differences of the event-located map)."""
    model, orbit, design = _fivelink_design()
    measurement = MeasurementModel(model.bodies)
    observer = high_gain_observer(orbit.controller, measurement, orbit.x0[: model.n_q], 40.0)
    n = model.n_x
    cycle = design.update.basis.cycle

    def stride(x: np.ndarray, e: np.ndarray) -> np.ndarray:
        state = np.concatenate([x, x - e])
        *_, last = simulate_steps(
            model, observer, orbit.domain, state, steps=len(cycle), update=design.update,
            rtol=INTEGRATOR_TOL, atol=INTEGRATOR_TOL,
        )  # fmt: skip
        return np.concatenate([last.x_plus[:n], last.x_plus[:n] - last.x_plus[n:]])

    zero = np.zeros(n)
    J = np.empty((2 * n, 2 * n))
    h = AUGMENTED_FD_STEP
    for i in range(2 * n):
        d = np.zeros(2 * n)
        d[i] = h
        plus = stride(orbit.x0 + d[:n], zero + d[n:])
        minus = stride(orbit.x0 - d[:n], zero - d[n:])
        J[:, i] = (plus - minus) / (2 * h)
    K = tuple(design.update.gains[c] for c in cycle)
    A_cl = stride_map(design.A, design.B, K)
    scale = np.abs(J).max()
    assert np.abs(J[n:, :n]).max() <= FD_RTOL * scale  # the error does not see the plant
    assert_allclose(J[:n, :n], A_cl, rtol=0, atol=FD_RTOL * scale)
