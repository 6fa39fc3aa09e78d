# %% [markdown]
# # 2. The gait and its exact closed-loop orbit
#
# `synth gait` optimized a periodic walking gait (IPOPT, Hermite-Simpson collocation) and
# `synth orbit` turned it into an *exact* periodic solution of the closed loop: the
# virtual constraints' q*(tau) of the unactuated coordinates come from the closed-loop
# orbit itself (Assumption 4), so the orbit stays periodic for every output matrix H.
# Here we load both, re-measure the exactness and plot the orbit.

# %%
import matplotlib.pyplot as plt
import numpy as np

from generated.biped3d import model
from synth.gaits.closed_loop import measure_exactness
from synth.gaits.gait import load_gait
from synth.gaits.orbit import load_orbit

gait = load_gait(model)
orbit = load_orbit(model)
print(f"speed {gait.speed:.3f} m/s, step time {gait.step_time:.4f} s, CMT {gait.cmt:.4f}")
print(f"stored: periodicity {orbit.periodicity_error:.2e}, invariance {orbit.invariance_error:.2e}")

# %% [markdown]
# Re-measured independently: the periodicity of the stride map and how far the flow
# leaves the zero dynamics manifold from random points on it (relative errors).

# %%
t, x, u = orbit.samples(120)
periodicity, invariance = measure_exactness(
    model, orbit.controller, orbit.domain, orbit.x0, x, u, trials=5, seed=1
)
print(f"re-measured: periodicity {periodicity:.2e}, invariance {invariance:.2e}")
assert periodicity < 1e-7 and invariance < 1e-7

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
for k, name in enumerate(model.coordinates):
    axes[0].plot(t, np.degrees(x[:, k]), label=name)
axes[0].set(xlabel="t (s)", ylabel="angle (deg)", title="q(t) over one step")
axes[0].legend(fontsize=7, ncol=3)
axes[1].plot(t, u)
axes[1].set(xlabel="t (s)", ylabel="torque (N m)", title="u*(t) over one step")
fig.tight_layout()
