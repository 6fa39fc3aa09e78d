# %% [markdown]
# # 5. The sec. 6 experiments (figs. 2-6)
#
# The stored design's controller and observer (a 40 rad/s high-gain observer if the
# design holds none; see the synthesis notebook), the friction cone enforced (mu = 0.6, a
# slip is a fall) and the torques recorded: the walk from a 90 % error in every velocity
# estimate (fig. 2), the same with a 70 N frontal push during 20 % of step 5 (fig. 3).
# `HZDSYNTH_NOTEBOOK_QUICK=1` walks 8 steps instead of the paper's 100; `synth run
# biped3d` runs all of it, figs. 4-6 included.

# %%
import os
import tempfile
from pathlib import Path

from IPython.display import Image, display

from generated.biped3d import model
from synth.control.observer import IMU_BODIES, MeasurementModel, high_gain_observer
from synth.design.results import stored_design
from synth.experiments import Push, WalkSettings, push_walk, velocity_error_walk
from synth.experiments import figures
from synth.gaits.orbit import load_orbit

steps = 8 if os.environ.get("HZDSYNTH_NOTEBOOK_QUICK") == "1" else 100
orbit = load_orbit(model)
controller, observer, source = stored_design(orbit)
if observer is None:
    observer = high_gain_observer(
        controller, MeasurementModel(IMU_BODIES), orbit.x0[: model.n_q], 40.0
    )
settings = WalkSettings(mu=0.6)
walk = velocity_error_walk(model, observer, orbit, steps=steps, settings=settings)
pushed = push_walk(model, observer, orbit, steps=steps, push=Push(), settings=settings)
for res in (walk, pushed):
    fate = "survived" if res.survived else f"fell in step {res.failure.step} ({res.failure.error})"
    print(
        f"{res.name}: {res.steps} steps, {fate}; final distance {res.final_distance:.3g}, "
        f"estimation error {res.final_estimation_error:.3g}, "
        f"peak torque {res.physical['peak_torque']:.0f} N m "
        f"({res.physical['peak_torque_ratio']:.2f}x the orbit's)"
    )

# %%
out = Path(tempfile.mkdtemp())
display(Image(str(figures.phase_portraits(walk, out / "fig2.png", paper_figure="2"))))
display(
    Image(
        str(
            figures.convergence(
                {"pushed": pushed, "not pushed": walk},
                out / "fig3.png",
                paper_figure="3",
                threshold=0.02,
            )
        )
    )
)

# %% [markdown]
# The pushed walk as an interactive 3D animation (meshcat's viewer: play, pause and a
# time slider, at real time; drag to orbit, scroll to zoom): the page `synth run` writes
# as `walk_push.html`, shown here in an iframe. `synth animate biped3d --push 70,0,0
# --velocity-error 0.9 -o walk.html` writes such a page on its own.

# %%
from modelgen.build import resolve_spec
from synth.experiments.animation import animate_walk

animation = animate_walk(model, resolve_spec("biped3d"), pushed, friction=0.6)
assert animation.push is not None and animation.frames > steps  # the push is drawn
animation
