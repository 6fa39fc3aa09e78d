"""Reading a design and walking with it loads no solver (cvxpy, Clarabel).

The robustness study's Dask workers load the stored design and simulate it; the file
format and the option modules, the robustness module itself and the walk must not
import the BMI engine's solver. Checked in a fresh interpreter, where nothing else has
loaded it yet.
"""

from __future__ import annotations

import json
import subprocess
import sys

from tests.test_layers import ROOT

#: Loads biped3d's stored design (the file, then the controller and observer on the
#: orbit) and walks one step with it, then prints which solver modules were imported.
PROBE = """
import json, sys
from generated.biped3d import model
import synth.design.options, synth.design.settings, synth.synthesis.settings
import synth.experiments.robustness
from synth.design.results import design_path, load_result, stored_design
from synth.experiments.walks import walk
from synth.gaits.orbit import load_orbit

orbit = load_orbit(model)
stored = load_result(design_path(model))
controller, observer, _ = stored_design(orbit)
walked = walk(model, observer, orbit, orbit.x0, orbit.x0, steps=1)
print(json.dumps({
    "parts": [stored.controller is not None, stored.observer is not None],
    "failure": None if walked.failure is None else walked.failure.message,
    "step_starts": len(walked.t_starts),
    "solvers": sorted(m for m in ("cvxpy", "clarabel") if m in sys.modules),
}))
"""


def test_loading_a_design_and_walking_imports_no_solver() -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, cwd=ROOT
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["parts"] == [True, True]  # the stored file holds both syntheses
    assert report["failure"] is None and report["step_starts"] == 2  # start, one impact
    assert report["solvers"] == []
