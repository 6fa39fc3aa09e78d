# %% [markdown]
# # 6. Your own robot from a TOML file
#
# The three-link walker of `examples/threelink.toml` (a torso on two legs, planar): build
# it with `modelgen`, optimize a gait, turn it into the exact closed-loop orbit and read
# the spectrum of its Poincaré Jacobian A11. The same steps as `modelgen build SPEC`,
# `synth gait SPEC` and `synth orbit SPEC`, into a temporary folder.

# %%
import shutil
import tempfile
from pathlib import Path

import numpy as np

from modelgen.build import build
from modelgen.runtime import GeneratedModel
from synth.analysis.linearization import OrbitLinearization
from synth.gaits.closed_loop import FRICTION, closed_loop_orbit
from synth.gaits.optimization import optimize_gait
from synth.gaits.options import options_for

examples = Path.cwd().parent / "examples" if Path.cwd().name == "notebooks" else Path("examples")
work = Path(tempfile.mkdtemp())
for name in ("threelink.toml", "threelink.gait.toml"):
    shutil.copy(examples / name, work / name)
print((work / "threelink.toml").read_text()[:600])

# %%
result = build(str(work / "threelink.toml"), work / "build")
model = GeneratedModel(result.package_dir)
print(model.name, model.coordinates, "actuated", model.actuated)
options = options_for(model, None, work / "threelink.toml")  # threelink.gait.toml beside it
gait = optimize_gait(model, options)
print(
    f"gait: {gait.speed:.3f} m/s, step time {gait.step_time:.4f} s, IPOPT {gait.solver['status']}"
)

# %%
orbit = closed_loop_orbit(model, gait, degree=40, mu=FRICTION)
print(f"orbit: periodicity {orbit.periodicity_error:.1e}, invariance {orbit.invariance_error:.1e}")
jac = OrbitLinearization.from_orbit(orbit).state_jacobian()
print("A11 eigenvalues:", np.round(jac.eigenvalues, 5), " rho", round(jac.spectral_radius, 5))
