"""Stored closed-loop orbits re-verify: exact for every controller parameter (Assumption 4)."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from modelgen.runtime import GeneratedModel
from synth.errors import SynthError
from synth.gaits.closed_loop import FRICTION, measure_exactness
from synth.gaits.orbit import ORBIT_FILE, ClosedLoopOrbit, OrbitFileError, load_orbit, save_orbit
from synth.gaits.phase import check_phase_monotone
from synth.sim.hybrid import simulate

#: Exactness targets of the gait issue, relative to the state and torque scales: the
#: orbit is a solution of the closed loop for every xi to integration accuracy.
PERIODICITY_REL = 1e-7
INVARIANCE_REL = 1e-7
#: Seeded random xi per invariance check (the issue asks for at least 10).
TRIALS = 10
SEED = 12


def _model(name: str) -> GeneratedModel:
    return importlib.import_module(f"generated.{name}").model  # type: ignore[no-any-return]


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_stored_orbit_is_exact_for_every_xi(name: str) -> None:
    model = _model(name)
    orbit = load_orbit(model)
    t, x, u = orbit.samples(120)
    assert t[-1] == pytest.approx(orbit.step_time, rel=1e-9)
    periodicity, invariance = measure_exactness(
        model, orbit.controller, orbit.domain, orbit.x0, x, u, trials=TRIALS, seed=SEED
    )
    assert periodicity <= PERIODICITY_REL, f"periodicity error {periodicity:.2e}"
    assert invariance <= INVARIANCE_REL, f"invariance error {invariance:.2e}"


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_phase_strictly_monotone_on_orbit(name: str) -> None:
    model = _model(name)
    orbit = load_orbit(model)
    t, x, _ = orbit.samples(60)
    rate = check_phase_monotone(
        model, orbit.domain, lambda s: x[int(np.argmin(np.abs(t - s)))], t[0], t[-1], 60
    )
    assert rate > 0.1  # rad/s: tau decreases briskly, so q*(tau) is well defined


def test_orbit_file_errors(tmp_path: Path) -> None:
    model = _model("fivelink")
    with pytest.raises(OrbitFileError, match=r"missing.json: file: cannot read"):
        load_orbit(model, tmp_path / "missing.json")
    good = json.loads((model.package_dir / ORBIT_FILE).read_text())
    bad = dict(good, model_hash="0" * 64)
    (tmp_path / "o.json").write_text(json.dumps(bad))
    with pytest.raises(OrbitFileError, match=r"o.json: model_hash: made for another build"):
        load_orbit(model, tmp_path / "o.json")
    cases = (("coefficients", [[1.0]]), ("gains", [1.0]), ("domain", "flight"),
             ("format", 2), ("degree", good["degree"] + 1), ("tau_end", good["tau_start"]),
             ("x0", [float("nan")] * len(good["x0"])), ("newton_residuals", 1e-9),
             ("step_time", "0.4"), ("extra", 1))  # fmt: skip
    for field, value in cases:
        (tmp_path / "o.json").write_text(json.dumps(dict(good, **{field: value})))
        with pytest.raises(OrbitFileError, match=rf"o.json: {field}: ") as exc:
            load_orbit(model, tmp_path / "o.json")
        assert isinstance(exc.value, SynthError) and "\n" not in str(exc.value)
    del good["x0"]
    (tmp_path / "o.json").write_text(json.dumps(good))
    with pytest.raises(OrbitFileError, match=r"x0: missing"):
        load_orbit(model, tmp_path / "o.json")


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_save_load_round_trip(name: str, tmp_path: Path) -> None:
    """load_orbit and save_orbit are inverse: one type, the same file, the same loop."""
    model = _model(name)
    orbit = load_orbit(model)
    assert isinstance(orbit, ClosedLoopOrbit)
    path = save_orbit(orbit, tmp_path / ORBIT_FILE)
    assert json.loads(path.read_text()) == json.loads((model.package_dir / ORBIT_FILE).read_text())
    again = load_orbit(model, path)
    assert save_orbit(again, tmp_path / "again.json").read_text() == path.read_text()
    np.testing.assert_array_equal(again.x0, orbit.x0)
    np.testing.assert_array_equal(again.controller.gains, orbit.controller.gains)
    x = orbit.x0 + 1e-3  # any state: the rebuilt controllers give the same torques
    np.testing.assert_array_equal(
        again.controller.control(orbit.domain, x), orbit.controller.control(orbit.domain, x)
    )
    # written atomically: no temporary files left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([ORBIT_FILE, "again.json"])


#: Friction coefficient of the ground the orbit must respect: the orbit module's own.
MU = FRICTION


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_orbit_keeps_contact_feasible(name: str) -> None:
    """A full stride on the orbit: unilateral contact and the friction cone hold."""
    model = _model(name)
    orbit = load_orbit(model)
    ctl = orbit.controller
    cycle = 2 if model.next_domain(orbit.domain) != orbit.domain else 1
    run = simulate(model, ctl, orbit.domain, orbit.x0, steps=cycle, mu=MU)
    for step in run.steps:
        assert step.min_normal_force > 0
        assert step.max_friction_ratio <= MU
        assert step.impulse[-1] > 0
