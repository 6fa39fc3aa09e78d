"""Virtual-constraint feedback: output dynamics, gains, symmetry, singular decoupling."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from modelgen.runtime import GeneratedModel
from synth.control.observer import MeasurementModel, Observer, ObserverGains
from synth.control.virtual_constraints import (
    DecouplingSingular,
    PhaseCurve,
    VirtualConstraintController,
    mirror_output_matrix,
    output_gains,
)
from tests.tolerances import (
    FD_STEP,
    INTEGRATOR_TOL,
    PHASE_CONTINUATION_ATOL,
    PHASE_END_CONTINUITY_RTOL,
)

ACTUATED = ("fivelink", "biped3d")
#: ddz from central differences of dz along the closed-loop field (step FD_STEP) vs the
#: commanded -k1 dz - k0 z: both are ~1e3-1e5 in size, FD truncation ~1e-10 relative.
OUTPUT_DYNAMICS_RTOL = 1e-6


def _model(name: str) -> GeneratedModel:
    return importlib.import_module(f"generated.{name}").model  # type: ignore[no-any-return]


def _controller(
    model: GeneratedModel, seed: int = 0
) -> tuple[VirtualConstraintController, np.ndarray]:
    """A controller on a smooth synthetic q*(tau) around a seeded configuration."""
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-0.3, 0.3, model.n_q)
    x0 = np.concatenate([q0, rng.uniform(-0.5, 0.5, model.n_q)])
    tau0 = model.phase(model.domains[0], q0)
    coefficients = np.zeros((model.n_q, 6))
    coefficients[:, 0] = q0
    coefficients[:, 1:] = 0.02 * rng.standard_normal((model.n_q, 5))
    curve = PhaseCurve(tau0 + 0.3, tau0 - 0.3, coefficients)
    curves = {d: curve for d in model.domains}
    xi = {d: VirtualConstraintController.actuated_selection(model) for d in model.domains}
    return VirtualConstraintController(model, curves, xi), x0


def test_gains_settle_in_20_ms() -> None:
    k0, k1 = output_gains(0.02)
    sol = solve_ivp(
        lambda _t, s: [s[1], -k1 * s[1] - k0 * s[0]],
        (0, 0.04),
        [1.0, 0.0],
        rtol=INTEGRATOR_TOL,
        atol=INTEGRATOR_TOL,
        dense_output=True,
    )
    assert sol.sol(0.02)[0] == pytest.approx(0.02, rel=1e-6)
    assert sol.sol(0.0199)[0] > 0.02 and abs(sol.sol(0.03)[0]) < 0.02


@pytest.mark.parametrize("name", ACTUATED)
def test_closed_loop_output_dynamics(name: str) -> None:
    """Along the closed-loop field, ddz = -k1 dz - k0 z (eq. 8) for random xi."""
    model = _model(name)
    ctl, x = _controller(model)
    k0, k1 = ctl.gains
    rng = np.random.default_rng(1)
    domain = model.domains[0]
    for _ in range(3):
        H = model.B.T + 0.2 * rng.standard_normal((model.n_u, model.n_q))
        xi = H.ravel(order="F")
        r = ctl.evaluate(domain, x, xi)
        plus = ctl.evaluate(domain, x + FD_STEP * r["dx"], xi)
        minus = ctl.evaluate(domain, x - FD_STEP * r["dx"], xi)
        ddz = (plus["dz"] - minus["dz"]) / (2 * FD_STEP)
        expected = -k1 * r["dz"] - k0 * r["z"]
        assert_allclose(
            ddz,
            expected,
            rtol=OUTPUT_DYNAMICS_RTOL,
            atol=OUTPUT_DYNAMICS_RTOL * np.max(np.abs(expected)),
        )
        # The torques drive the plant's own dynamics to the same acceleration.
        assert_allclose(model.dynamics(domain, x, r["u"]), r["dx"], rtol=1e-9, atol=1e-9)


def test_mirrored_actuated_selection_is_itself() -> None:
    model = _model("biped3d")
    assert model.symmetry is not None
    H0 = model.B.T
    assert_allclose(mirror_output_matrix(H0, model.symmetry, model.B), H0, atol=0)


def test_singular_decoupling_names_domain_and_phase() -> None:
    model = _model("fivelink")
    ctl, x = _controller(model)
    H = model.B.T.copy()
    H[1] = H[0]  # two identical outputs: L_g L_f z has rank n_u - 1
    with pytest.raises(DecouplingSingular, match=r"domain 'stance'.*phase tau = "):
        ctl.control("stance", x, H.ravel(order="F"))


def test_observer_with_exact_estimate_reproduces_state_feedback() -> None:
    """With x_hat = x the output-feedback loop equals the state-feedback loop."""
    model = _model("fivelink")
    ctl, x = _controller(model)
    measurement = MeasurementModel(model.bodies, ("pitch",))
    L0 = {"stance": np.random.default_rng(2).standard_normal((model.n_x, measurement.size))}
    obs = Observer(ctl, measurement, ObserverGains(L0, {"stance": 0.05}))
    assert obs.gains.eta("stance").shape == (model.n_x * measurement.size + 1,)
    r = obs.evaluate("stance", x, x)
    state_feedback = ctl.evaluate("stance", x)
    assert_allclose(r["dx"], state_feedback["dx"], rtol=1e-12, atol=1e-9)
    assert_allclose(r["dx_hat"], state_feedback["dx"], rtol=1e-12, atol=1e-9)
    assert_allclose(r["y_error"], 0.0, atol=0)


def test_phase_curves_continue_along_their_tangent_beyond_the_step() -> None:
    """Past both ends (and the margin): C1 at the widened ends, tangent beyond, SX = numpy."""
    from generated.biped3d import model as biped3d
    from synth.control.virtual_constraints import PHASE_MARGIN, chebyshev_series_function
    from synth.gaits.orbit import load_orbit

    curve = load_orbit(biped3d).controller.curves["R"]
    series = chebyshev_series_function(biped3d.n_q, curve.coefficients.shape[1])

    def compiled(tau: float) -> list[np.ndarray]:
        rng = [curve.tau_start, curve.tau_end]
        return [np.asarray(v).ravel() for v in series(tau, curve.flat(), rng)]

    lo, hi = sorted((curve.tau_start, curve.tau_end))
    span = hi - lo
    margin = PHASE_MARGIN * span  # the series runs this far past the range
    for end, outward in ((lo - margin, -1.0), (hi + margin, 1.0)):
        inner = [np.asarray(v) for v in curve(end - outward * 1e-10 * span)]
        outer = [np.asarray(v) for v in curve(end + outward * 1e-10 * span)]
        for a, b, order in zip(inner[:2], outer[:2], range(2), strict=True):
            scale = max(1.0, float(np.max(np.abs(a))))
            assert np.max(np.abs(a - b)) <= PHASE_END_CONTINUITY_RTOL * scale, order
        q_end, d1_end, _ = curve(end)
        far = end + outward * 0.3 * span
        q, d1, d2 = curve(far)
        np.testing.assert_allclose(q, q_end + (far - end) * d1_end, rtol=0,
                                   atol=PHASE_CONTINUATION_ATOL)  # fmt: skip
        np.testing.assert_allclose(d1, d1_end, rtol=0, atol=PHASE_CONTINUATION_ATOL)
        assert np.all(d2 == 0.0)
        sx = [
            np.asarray(v).ravel()
            for v in series(far, curve.flat(), [curve.tau_start, curve.tau_end])
        ]
        for a, b in zip(sx, (q, d1, d2), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=PHASE_CONTINUATION_ATOL)
        assert np.max(np.abs(q)) < 2.0  # rad: bounded (the raw series there: ~1e11)
    inside = 0.5 * (lo + hi)  # on the range the series itself, SX and numpy alike
    sx = [
        np.asarray(v).ravel()
        for v in series(inside, curve.flat(), [curve.tau_start, curve.tau_end])
    ]
    for a, b in zip(sx, curve(inside), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=PHASE_CONTINUATION_ATOL)
