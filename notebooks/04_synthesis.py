# %% [markdown]
# # 4. The syntheses (sec. 6.3-6.4): output matrices and observer gains by BMI
#
# Each BMI step moves the parameters and the Lyapunov weight W together (a convex-concave
# inner approximation of LMI (42)) under I <= W <= kappa I, so every accepted step
# certifies the *true* Jacobian at a rate r with ||A^k|| <= sqrt(kappa) r^k. This notebook
# reads the stored design and plots its iterations; with `HZDSYNTH_NOTEBOOK_FULL=1` it
# first reruns the controller synthesis (about 1.5 minutes on 2 cores).

# %%
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from generated.biped3d import model
from synth.design.results import design_path, load_result

if os.environ.get("HZDSYNTH_NOTEBOOK_FULL") == "1":
    from dataclasses import replace

    from synth.design.run import design
    from synth.design.settings import settings_for
    from synth.gaits.orbit import load_orbit

    ctl, _ = settings_for(model)
    result, _ = design(model, load_orbit(model), replace(ctl, modulo_yaw=True), None)
else:
    result = load_result(design_path(model))
ctl = result.controller
print(f"controller ({'modulo yaw' if ctl.modulo_yaw else 'full state'}): {ctl.reason}")
print(
    f"rho per stride {ctl.spectral_radius_initial:.4g} -> {ctl.spectral_radius_final:.4g}"
    f" (CVODES reference {ctl.spectral_radius_reference:.10g})"
)
print(
    f"per step {np.sqrt(ctl.spectral_radius_initial):.4g} -> {np.sqrt(ctl.spectral_radius_final):.4g}"
    " (paper 4.0307 -> 0.7621)"
)
print(
    f"max_k ||A11^k|| = {ctl.transient_bound:.3g}, certified rate {ctl.certified_rate:.4g},"
    f" kappa {ctl.kappa:g}"
)

# %% [markdown]
# The observer (the 15 IMU angles; the BMI moves the per-channel high-gain family) and its
# nonlinear test: the paper's 90 % velocity-estimate error, 0.1x and 1.9x, in the designed
# loop.

# %%
obs = result.observer
if obs is not None:
    print(
        f"observer: rho per stride {obs.spectral_radius_initial:.4g} -> "
        f"{obs.spectral_radius_final:.3g} in {len(obs.iterations)} iterations "
        f"(per step {np.sqrt(obs.spectral_radius_final):.3g}, paper 0.0053)"
    )
    test = obs.nonlinear or {}
    step1, step5 = (test.get(k, float("nan")) for k in ("reduction_step1", "reduction_step5"))
    print(
        f"nonlinear test passed: {test.get('passed')}; error x{step1:.3g} after step 1, "
        f"x{step5:.3g} after step 5, {test.get('steps_walked')} steps walked"
    )

# %% [markdown]
# The per-iteration record: the certified rate falls at every accepted step; the spectral
# radius follows it from above.

# %%
its = [it for it in ctl.iterations if it.accepted]
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.semilogy([it.iteration for it in its], [it.rate for it in its], "o-", label="certified rate")
ax.semilogy([it.iteration for it in its], [it.radius for it in its], "s-", label="rho(A11)")
ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
ax.set(xlabel="BMI iteration", ylabel="per stride", title="controller synthesis, biped3d")
ax.legend()
fig.tight_layout()

# %% [markdown]
# The stored W is a certificate anyone can re-check: A11 W A11^T <= r^2 W.

# %%
from synth.analysis.linearization import OrbitLinearization
from synth.design.results import controller_from_result
from synth.design.tracking import reduce_index
from synth.gaits.orbit import load_orbit

orbit = load_orbit(model)
designed = controller_from_result(ctl, orbit)  # the design's xi and output gains
lin = OrbitLinearization.from_orbit(orbit, controller=designed)
A11 = lin.state_jacobian(designed.xi).A11
k = model.coordinates.index(ctl.notes["yaw_coordinate"])
A = reduce_index(A11, lin.section.index(k)) if ctl.modulo_yaw else A11
W = np.asarray(ctl.W)
gap = ctl.certified_rate**2 * W - A @ W @ A.T
print("min eigenvalue of r^2 W - A W A^T:", np.linalg.eigvalsh(0.5 * (gap + gap.T))[0])
print("cond(W) =", np.linalg.cond(W))
