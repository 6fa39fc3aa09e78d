"""Stored closed-loop orbits re-verify: exact for every controller parameter (Assumption 4)."""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from modelgen.runtime import GeneratedModel
from synth.gaits.orbit import ORBIT_FILE, load_orbit, measure_exactness
from synth.gaits.phase import check_phase_monotone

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
    with pytest.raises(ValueError, match=r"cannot read"):
        load_orbit(model, tmp_path / "missing.json")
    good = json.loads((model.package_dir / ORBIT_FILE).read_text())
    bad = dict(good, model_hash="0" * 64)
    (tmp_path / "o.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"model_hash: made for another build"):
        load_orbit(model, tmp_path / "o.json")
    del good["x0"]
    (tmp_path / "o.json").write_text(json.dumps(good))
    with pytest.raises(ValueError, match=r"x0: missing"):
        load_orbit(model, tmp_path / "o.json")


#: Friction coefficient of the gait design (synth.gaits.orbit.FRICTION, gait optimization).
MU = 0.6


@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_orbit_keeps_contact_feasible(name: str) -> None:
    """A full stride on the orbit: unilateral contact and the friction cone hold."""
    model = _model(name)
    orbit = load_orbit(model)
    ctl = orbit.controller
    cycle = 2 if model.next_domain(orbit.domain) != orbit.domain else 1
    run = ctl.simulate(orbit.domain, orbit.x0, steps=cycle, mu=MU)
    for step in run.steps:
        assert step.min_normal_force > 0
        assert step.max_friction_ratio <= MU
        assert step.impulse[-1] > 0
