# %% [markdown]
# # 3. Theorem 1: the block-triangular Poincaré Jacobian
#
# With the controller acting on the observer's estimate, the Poincaré map of the
# augmented state (x, e = x - x_hat) has the Jacobian
# A = [[A11(xi), A12], [0, A22(eta)]] (eqs. 17-34): A11 depends on the output matrices
# only, A22 on the observer gains only, and the spectrum of A is the union of theirs.
# Proposition 1: with a yaw-free phasing variable and yaw-free outputs, the first columns
# of A11 and A22 are e1 (the heading is neutrally stable). We compute A by the
# variational equations and check all of it.

# %%
import numpy as np

from generated.biped3d import model
from synth.analysis.linearization import OrbitLinearization
from synth.analysis.structure import (
    eigenvalue_union_error,
    lower_left_block,
    yaw_column_error,
)
from synth.control.observer import IMU_BODIES, MeasurementModel, high_gain_observer
from synth.gaits.orbit import load_orbit

orbit = load_orbit(model)
measurement = MeasurementModel(IMU_BODIES)  # roll, pitch and yaw of five bodies
observer = high_gain_observer(orbit.controller, measurement, orbit.x0[: model.n_q], 40.0)
lin = OrbitLinearization.prepare(
    model, orbit.controller, orbit.domain, orbit.x0, orbit.step_times,
    measurement=measurement, gains=observer.gains,
)  # fmt: skip
jac = lin.augmented_jacobian(observer.gains)
n = model.n_x
print("A is", jac.A.shape, "; the section charts drop one coordinate:", jac.A_reduced.shape)

# %% [markdown]
# The structure, each as a relative number (0 up to round-off). The IMU yaw angles make
# the measurements depend on the yaw, so Prop. 1 holds for A11 only: the observer
# corrects a yaw error (A22's yaw column is not e1).

# %%
A, A11, A22 = jac.A, jac.state.A11, jac.error.A22
print(f"lower-left block |A21| / |A|          {lower_left_block(A, n):.2e}")
print(
    f"spec(A) vs spec(A11) and spec(A22)    {eigenvalue_union_error(jac.A_reduced, A11, A22):.2e}"
)
yaw = model.coordinates.index("qz")
print(f"Prop. 1: first column of A11 is e1    {yaw_column_error(A11, yaw):.2e}")
rho11 = float(np.max(np.abs(np.linalg.eigvals(A11))))
rho22 = float(np.max(np.abs(np.linalg.eigvals(A22))))
print(f"rho(A11) at xi0 = {rho11:.4f} per stride ({np.sqrt(rho11):.4f} per step; paper 4.0307)")
print(f"rho(A22), 40 rad/s high-gain observer = {rho22:.3g} per stride")
assert lower_left_block(A, n) < 1e-9 and yaw_column_error(A11, yaw) < 1e-7
