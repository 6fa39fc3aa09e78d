# %% [markdown]
# # 1. A generated model: build, inspect, check against Pinocchio
#
# The paper's 3D biped (sec. 6.1) is built in: `modelgen` derived it with SymPy and emitted
# CasADi functions and C, compiled on first use. Here we load it, look at its
# coordinates, domains and mass matrix, and check the floating-base dynamics against
# Pinocchio on the URDF exported from the same spec.

# %%
import numpy as np
import pinocchio as pin

from generated.biped3d import model
from modelgen.build import resolve_spec
from modelgen.urdf_export import EXTENDED_BASE_JOINTS, export_urdf

print(model.name, "coordinates:", model.coordinates)
print("actuated:", model.actuated, " domains:", model.domains)
print("n_q =", model.n_q, " n_u =", model.n_u, " hash", model.meta["hash"][:12])

# %% [markdown]
# The stance-domain mass matrix at a random configuration is symmetric positive definite.

# %%
rng = np.random.default_rng(0)
q = rng.uniform(-0.5, 0.5, model.n_q)
M = model.M(model.domains[0], q)
print("asymmetry", np.max(np.abs(M - M.T)), " smallest eigenvalue", np.linalg.eigvalsh(M)[0])

# %% [markdown]
# Pinocchio's CRBA and non-linear effects on the exported URDF, against our extended
# (floating-base) `M_e` and `h_e` at random states.

# %%
spec = resolve_spec("biped3d")  # the built-in spec (a RobotSpec)
pmodel = pin.buildModelFromXML(export_urdf(spec))
pmodel.gravity.linear = np.array([0.0, 0.0, -spec.gravity])
data = pmodel.createData()
ours = list(EXTENDED_BASE_JOINTS[spec.dimension]) + list(spec.coordinates)
perm = [pmodel.joints[list(pmodel.names).index(o)].idx_q for o in ours]
worst = 0.0
for _ in range(5):
    qe = rng.uniform(-0.5, 0.5, model.n_qe)
    dqe = rng.uniform(-1.0, 1.0, model.n_qe)
    qp, vp = np.zeros(pmodel.nq), np.zeros(pmodel.nv)
    qp[perm], vp[perm] = qe, dqe
    Mp = pin.crba(pmodel, data, qp)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    hp = pin.nonLinearEffects(pmodel, data, qp, vp)
    q_joint = qe[model.n_t :]
    worst = max(
        worst,
        float(np.max(np.abs(model.M_e(q_joint) - Mp[np.ix_(perm, perm)]))),
        float(np.max(np.abs(model.h_e(q_joint, dqe, np.zeros(1)) - hp[perm]))),
    )
print(f"largest difference to Pinocchio: {worst:.2e}")
assert worst < 1e-9
