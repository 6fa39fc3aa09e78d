"""URDF export of the extended model, URDF + sidecar import, and a Pinocchio cross-check."""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from modelgen.errors import SpecError
from modelgen.loader import load_spec
from modelgen.spec import RobotSpec, parse_spec
from modelgen.urdf_export import EXTENDED_BASE_JOINTS, export_urdf
from modelgen.urdf_import import spec_from_urdf_sidecar

pinocchio = pytest.importorskip("pinocchio")

# Export writes floats in Python's shortest round-trip form, so a round trip is exact up to
# the re-normalisation of joint axes (one ulp); 1e-12 leaves ample margin.
ROUNDTRIP_TOL = 1e-12
# Merged inertias and re-based joint frames go through a few 3x3 products and an
# rpy <-> matrix conversion of O(1) numbers: round-off is ~1e-16, so 1e-12 is safe.
MERGE_TOL = 1e-12
# Forward kinematics over chains of <= 8 joints with O(1) lengths and angles: each product
# adds ~1e-16 relative error; 1e-10 separates round-off from any modelling mismatch
# (a wrong sign or axis gives errors of order 1e-2 and more).
FK_TOL = 1e-10
# Total mass is a sum of a handful of O(1) numbers.
MASS_TOL = 1e-12
SEED = 20240611
N_RANDOM_CONFIGURATIONS = 5

PLANAR_MODEL = """
[model]
name = "threelink"
title = "Planar three-link biped"
dimension = 2
gravity = 9.81
slope = 0.01
coordinates = ["qT", "q1", "q2"]
actuated = ["q1", "q2"]
sources = ["hand-written test model"]
sketch = "torso on two legs"
conventions = "qT absolute, q1 q2 relative"
[base]
body = "torso"
coordinates = [{ name = "qT", axis = "x" }]
"""
PLANAR_TREE = """
[[bodies]]
name = "torso"
mass = 10.0
com = [0.0, 0.0, 0.3]
inertia = [0.8, 0.7, 0.1, 0.0, 0.0, 0.0]
[[bodies]]
name = "leg1"
mass = 5.0
com = [0.0, 0.01, -0.25]
inertia = [0.1, 0.1, 0.01, 0.0, 0.0, 0.0]
[[bodies]]
name = "leg2"
mass = 5.5
com = [0.0, -0.01, -0.25]
inertia = [0.11, 0.1, 0.02, 0.0, 0.0, 0.0]
[[joints]]
name = "q1"
parent = "torso"
child = "leg1"
origin = [0.0, 0.0, -0.05]
axis = [1.0, 0.0, 0.0]
[[joints]]
name = "q2"
parent = "torso"
child = "leg2"
origin = [0.0, 0.0, -0.05]
axis = [-1.0, 0.0, 0.0]
[[points]]
name = "hip"
body = "torso"
position = [0.0, 0.0, -0.05]
[[points]]
name = "foot1"
body = "leg1"
position = [0.0, 0.0, -0.5]
[[points]]
name = "foot2"
body = "leg2"
position = [0.0, 0.0, -0.5]
[[points]]
name = "head"
body = "torso"
position = [0.0, 0.02, 0.6]
"""
PLANAR_DOMAINS = """
[[domains]]
name = "step"
stance = "foot1"
swing = "foot2"
hip = "hip"
next = "step"
[domains.relabel]
q1 = "q2"
q2 = "q1"
"""

SPATIAL_MODEL = """
[model]
name = "biped3d"
dimension = 3
coordinates = ["yaw", "pitch", "roll", "hl1", "hl2", "kl", "hr1", "hr2", "kr"]
actuated = ["hl1", "hl2", "kl", "hr1", "hr2", "kr"]
[base]
body = "pelvis"
coordinates = [{ name = "yaw", axis = "z" }, { name = "pitch", axis = "y" },
               { name = "roll", axis = "x" }]
"""
SPATIAL_TREE = """
[[bodies]]
name = "pelvis"
mass = 8.0
com = [0.0, 0.01, 0.1]
inertia = [0.09, 0.07, 0.05, 0.004, -0.002, 0.003]
[[bodies]]
name = "hipl"            # massless link between the two hip axes
mass = 0.0
[[bodies]]
name = "thighl"
mass = 3.0
com = [0.01, 0.0, -0.2]
inertia = [0.04, 0.035, 0.012, 0.001, 0.002, -0.0015]
[[bodies]]
name = "shinl"
mass = 2.0
com = [0.0, 0.005, -0.18]
inertia = [0.03, 0.028, 0.006, 0.0005, 0.0, 0.001]
[[bodies]]
name = "hipr"
mass = 0.0
[[bodies]]
name = "thighr"
mass = 3.0
com = [-0.01, 0.0, -0.2]
inertia = [0.04, 0.035, 0.012, -0.001, -0.002, -0.0015]
[[bodies]]
name = "shinr"
mass = 2.0
com = [0.0, 0.005, -0.18]
inertia = [0.03, 0.028, 0.006, -0.0005, 0.0, 0.001]
[[joints]]
name = "hl1"
parent = "pelvis"
child = "hipl"
origin = [0.1, 0.0, 0.0]
rpy = [0.1, 0.0, 0.05]
axis = [0.0, 0.0, 1.0]
[[joints]]
name = "hl2"
parent = "hipl"
child = "thighl"
rpy = [0.0, 0.2, 0.0]
axis = [1.0, 0.0, 0.0]
[[joints]]
name = "kl"
parent = "thighl"
child = "shinl"
origin = [0.0, 0.0, -0.4]
axis = [1.0, 0.1, 0.0]          # not unit: normalised by the parser
[[joints]]
name = "hr1"
parent = "pelvis"
child = "hipr"
origin = [-0.1, 0.0, 0.0]
rpy = [-0.1, 0.0, -0.05]
axis = [0.0, 0.0, 1.0]
[[joints]]
name = "hr2"
parent = "hipr"
child = "thighr"
rpy = [0.0, 0.2, 0.0]
axis = [1.0, 0.0, 0.0]
[[joints]]
name = "kr"
parent = "thighr"
child = "shinr"
origin = [0.0, 0.0, -0.4]
axis = [1.0, -0.1, 0.0]
[[points]]
name = "hip"
body = "pelvis"
position = [0.0, 0.0, 0.0]
[[points]]
name = "footl"
body = "shinl"
position = [0.0, 0.02, -0.4]
[[points]]
name = "footr"
body = "shinr"
position = [0.0, 0.02, -0.4]
"""
SPATIAL_DOMAINS = """
[[domains]]
name = "left"
stance = "footl"
swing = "footr"
hip = "hip"
next = "right"
[[domains]]
name = "right"
stance = "footr"
swing = "footl"
hip = "hip"
next = "left"
[symmetry]
yaw = "-yaw"
roll = "-roll"
hl1 = "-hr1"
hr1 = "-hl1"
hl2 = "hr2"
hr2 = "hl2"
kl = "kr"
kr = "kl"
"""

MODELS = {
    "planar": (PLANAR_MODEL, PLANAR_TREE, PLANAR_DOMAINS),
    "spatial": (SPATIAL_MODEL, SPATIAL_TREE, SPATIAL_DOMAINS),
}


def make_spec(kind: str) -> RobotSpec:
    model, tree, domains = MODELS[kind]
    return parse_spec(model + tree + domains, source=f"{kind}.toml")


def write_sidecar(tmp_path: Path, kind: str, urdf_text: str, *, minimal: bool = False) -> Path:
    """Write robot.urdf and a sidecar robot.toml; return the sidecar's path."""
    (tmp_path / "robot.urdf").write_text(urdf_text)
    model, _, domains = MODELS[kind]
    if minimal:  # only what an extended URDF cannot provide: no [base], no coordinates
        spec = make_spec(kind)
        model = (
            f'[model]\nname = "{spec.name}"\ndimension = {spec.dimension}\n'
            f"actuated = {list(spec.actuated)!r}\n".replace("'", '"')
        )
    sidecar = tmp_path / "robot.toml"
    sidecar.write_text('urdf = "robot.urdf"\n' + model + domains)
    return sidecar


def assert_close(a: object, b: object, tol: float) -> None:
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=tol)


def assert_same_tree(got: RobotSpec, want: RobotSpec) -> None:
    assert [b.name for b in got.bodies] == [b.name for b in want.bodies]
    for g, w in zip(got.bodies, want.bodies, strict=True):
        assert g.mass == pytest.approx(w.mass, abs=ROUNDTRIP_TOL)
        assert_close(g.com, w.com, ROUNDTRIP_TOL)
        assert_close(g.inertia, w.inertia, ROUNDTRIP_TOL)
    assert [(j.name, j.parent, j.child) for j in got.joints] == [
        (j.name, j.parent, j.child) for j in want.joints
    ]
    for g, w in zip(got.joints, want.joints, strict=True):
        assert_close(g.origin, w.origin, ROUNDTRIP_TOL)
        assert_close(g.rpy, w.rpy, ROUNDTRIP_TOL)
        assert_close(g.axis, w.axis, ROUNDTRIP_TOL)
    assert [(p.name, p.body) for p in got.points] == [(p.name, p.body) for p in want.points]
    for g, w in zip(got.points, want.points, strict=True):
        assert_close(g.position, w.position, ROUNDTRIP_TOL)
    assert got.coordinates == want.coordinates
    assert got.actuated == want.actuated
    assert got.base_body == want.base_body
    assert got.base_rotations == want.base_rotations
    assert got.dimension == want.dimension
    assert got.domains == want.domains
    assert got.symmetry == want.symmetry


# --- independent forward kinematics of a spec (URDF conventions, spec.py docstring) ---------


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def rot_rpy(rpy: tuple[float, float, float]) -> np.ndarray:
    ex, ey, ez = np.eye(3)
    return rot_axis(ez, rpy[2]) @ rot_axis(ey, rpy[1]) @ rot_axis(ex, rpy[0])


WORLD_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


def body_poses(spec: RobotSpec, q_e: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World (rotation, position) of every body at the extended coordinates ``q_e``."""
    n_t = len(spec.translation_axes)
    position = np.zeros(3)
    for axis, value in zip(spec.translation_axes, q_e[:n_t], strict=True):
        position += value * WORLD_AXES[axis]
    q = dict(zip(spec.coordinates, q_e[n_t:], strict=True))
    rotation = np.eye(3)
    for r in spec.base_rotations:
        rotation = rotation @ rot_axis(WORLD_AXES[r.axis], q[r.name])
    poses = {spec.base_body: (rotation, position)}
    pending = list(spec.joints)
    while pending:
        j = next(j for j in pending if j.parent in poses)
        pending.remove(j)
        rp, pp = poses[j.parent]
        poses[j.child] = (
            rp @ rot_rpy(j.rpy) @ rot_axis(np.array(j.axis), q[j.name]),
            pp + rp @ np.array(j.origin),
        )
    return poses


def center_of_mass(spec: RobotSpec, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    total = sum(b.mass for b in spec.bodies)
    return (
        sum(b.mass * (poses[b.name][1] + poses[b.name][0] @ np.array(b.com)) for b in spec.bodies)
        / total
    )


# --- export ---------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", MODELS)
def test_export_is_deterministic_and_formatted(kind: str) -> None:
    spec = make_spec(kind)
    text = export_urdf(spec)
    assert text == export_urdf(make_spec(kind))
    lines = text.splitlines()
    q_e = list(EXTENDED_BASE_JOINTS[spec.dimension]) + list(spec.coordinates)
    assert lines[1] == (
        f"<!-- generated by modelgen from {spec.name}; extended coordinates: {', '.join(q_e)} -->"
    )
    assert "\t" not in text and text.endswith("</robot>\n")
    for line in lines:
        indent = len(line) - len(line.lstrip(" "))
        assert indent % 2 == 0, line
    assert 'type="continuous"' not in text


@pytest.mark.parametrize("kind", MODELS)
def test_pinocchio_loads_extended_model(kind: str) -> None:
    spec = make_spec(kind)
    model = pinocchio.buildModelFromXML(export_urdf(spec))
    assert model.nq == spec.n_qe
    assert model.nv == spec.n_qe
    expected = list(EXTENDED_BASE_JOINTS[spec.dimension]) + list(spec.coordinates)
    assert list(model.names)[1:] == expected  # names[0] is Pinocchio's "universe"
    assert all(model.nqs[i] == 1 for i in range(1, model.njoints))
    for p in spec.points:
        assert model.existFrame(p.name)
    total = sum(b.mass for b in spec.bodies)
    assert pinocchio.computeTotalMass(model) == pytest.approx(total, abs=MASS_TOL)


def check_kinematics(spec: RobotSpec, *, same_order: bool) -> None:
    """Body frames, points and COM of Pinocchio agree with an independent FK."""
    model = pinocchio.buildModelFromXML(export_urdf(spec))
    data = model.createData()
    q_e_names = list(EXTENDED_BASE_JOINTS[spec.dimension]) + list(spec.coordinates)
    index = [model.joints[model.getJointId(n)].idx_q for n in q_e_names]
    assert (index == list(range(spec.n_qe))) == same_order
    rng = np.random.default_rng(SEED)
    for _ in range(N_RANDOM_CONFIGURATIONS):
        q_e = rng.uniform(-1.0, 1.0, spec.n_qe)
        q_pin = np.zeros(model.nq)
        q_pin[index] = q_e
        pinocchio.framesForwardKinematics(model, data, q_pin)
        poses = body_poses(spec, q_e)
        for name, (rot, pos) in poses.items():
            frame = data.oMf[model.getFrameId(name)]
            assert_close(frame.rotation, rot, FK_TOL)
            assert_close(frame.translation, pos, FK_TOL)
        for p in spec.points:
            rot, pos = poses[p.body]
            frame = data.oMf[model.getFrameId(p.name)]
            assert_close(frame.translation, pos + rot @ np.array(p.position), FK_TOL)
        com = pinocchio.centerOfMass(model, data, q_pin)
        assert_close(com, center_of_mass(spec, poses), FK_TOL)


@pytest.mark.parametrize("kind", MODELS)
def test_pinocchio_coordinates_are_the_extended_coordinates(kind: str) -> None:
    check_kinematics(make_spec(kind), same_order=True)


def test_export_notes_a_different_pinocchio_order() -> None:
    model = PLANAR_MODEL.replace('["qT", "q1", "q2"]', '["qT", "q2", "q1"]')
    spec = parse_spec(model + PLANAR_TREE + PLANAR_DOMAINS)
    lines = export_urdf(spec).splitlines()
    assert lines[2] == (
        "<!-- note: Pinocchio orders its coordinates differently: base_y, base_z, qT, q1, q2 -->"
    )


# --- round trip through a sidecar -----------------------------------------------------------


@pytest.mark.parametrize("minimal", [False, True], ids=["full-sidecar", "minimal-sidecar"])
@pytest.mark.parametrize("kind", MODELS)
def test_round_trip(tmp_path: Path, kind: str, minimal: bool) -> None:
    spec = make_spec(kind)
    text = export_urdf(spec)
    sidecar = write_sidecar(tmp_path, kind, text, minimal=minimal)
    back = load_spec(sidecar)
    assert_same_tree(back, spec)
    assert back.name == spec.name
    # source_text: the sidecar, then the URDF as TOML comments (hashes see both files)
    assert back.source_text.startswith(sidecar.read_text().rstrip())
    assert tomllib.loads(back.source_text) == tomllib.loads(sidecar.read_text())
    assert all(f"# {line}" in back.source_text for line in text.splitlines())
    if not minimal:
        for attr in ("title", "gravity", "slope", "sources", "sketch", "conventions"):
            assert getattr(back, attr) == getattr(spec, attr)
        assert export_urdf(back) == text


def test_sidecar_entry_point_matches_load_spec(tmp_path: Path) -> None:
    sidecar = write_sidecar(tmp_path, "planar", export_urdf(make_spec("planar")))
    text = sidecar.read_text()
    direct = spec_from_urdf_sidecar(tomllib.loads(text), "robot.toml", tmp_path, text)
    assert direct == load_spec(sidecar)


# --- import of a plain URDF tree with fixed joints -------------------------------------------

PLAIN_URDF = """<?xml version="1.0"?>
<robot name="hopper">
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.1" ixy="0.001" ixz="0" iyy="0.09" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <link name="battery">
    <inertial>
      <origin xyz="0.01 0 0" rpy="0.3 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.004"/>
    </inertial>
    <visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual>
  </link>
  <link name="mount"/>
  <link name="leg">
    <inertial>
      <origin xyz="0 0 -0.2" rpy="0 0.4 0.1"/>
      <mass value="2"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.015"/>
    </inertial>
  </link>
  <link name="foot"/>
  <link name="sensor_link"/>
  <joint name="battery_joint" type="fixed">
    <parent link="torso"/><child link="battery"/>
    <origin xyz="0 0.05 0.1" rpy="0 0 0.5"/>
  </joint>
  <joint name="mount_joint" type="fixed">
    <parent link="torso"/><child link="mount"/>
    <origin xyz="0 0 -0.1" rpy="0.2 0.1 -0.3"/>
  </joint>
  <joint name="q1" type="continuous">
    <parent link="mount"/><child link="leg"/>
    <origin xyz="0.05 0 0" rpy="0.1 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="foot_joint" type="fixed">
    <parent link="leg"/><child link="foot"/>
    <origin xyz="0 0 -0.4"/>
  </joint>
  <joint name="sensor" type="fixed">
    <parent link="mount"/><child link="sensor_link"/>
    <origin xyz="0 0.1 0"/>
  </joint>
</robot>
"""
PLAIN_SIDECAR = """urdf = "hopper.urdf"
[model]
dimension = 3
actuated = ["q1"]
[base]
coordinates = [{ name = "yaw", axis = "z" }, { name = "pitch", axis = "y" },
               { name = "roll", axis = "x" }]
[[points]]
name = "toe"
body = "mount"              # a link merged into torso: re-expressed there
position = [0.0, 0.05, 0.0]
[[domains]]
name = "hop"
stance = "foot"
swing = "toe"
hip = "sensor"
next = "hop"
"""


def write_plain(tmp_path: Path, urdf: str = PLAIN_URDF, sidecar: str = PLAIN_SIDECAR) -> Path:
    (tmp_path / "hopper.urdf").write_text(urdf)
    path = tmp_path / "hopper.toml"
    path.write_text(sidecar)
    return path


def shift(mass: float, d: np.ndarray) -> np.ndarray:
    return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))


def test_plain_urdf_with_fixed_joints(tmp_path: Path) -> None:
    spec = load_spec(write_plain(tmp_path))
    assert spec.name == "hopper"
    assert spec.base_body == "torso"
    assert [b.name for b in spec.bodies] == ["torso", "leg"]
    assert spec.coordinates == ("yaw", "pitch", "roll", "q1")

    # torso + battery (fixed, rotated inertial frame) by the parallel-axis theorem
    r_bat = rot_rpy((0, 0, 0.5))
    c_bat = np.array([0, 0.05, 0.1]) + r_bat @ np.array([0.01, 0, 0])
    i_bat = r_bat @ rot_rpy((0.3, 0, 0)) @ np.diag([0.002, 0.003, 0.004])
    i_bat = i_bat @ (r_bat @ rot_rpy((0.3, 0, 0))).T
    c_tor = np.array([0, 0, 0.2])
    i_tor = np.array([[0.1, 0.001, 0], [0.001, 0.09, 0], [0, 0, 0.05]])
    com = (4 * c_tor + 1 * c_bat) / 5
    torso = spec.body("torso")
    assert torso.mass == pytest.approx(5.0, abs=MERGE_TOL)
    assert_close(torso.com, com, MERGE_TOL)
    assert_close(
        torso.inertia, i_tor + shift(4, c_tor - com) + i_bat + shift(1, c_bat - com), MERGE_TOL
    )

    leg = spec.body("leg")
    r_in = rot_rpy((0, 0.4, 0.1))
    assert_close(leg.com, (0, 0, -0.2), MERGE_TOL)
    assert_close(leg.inertia, r_in @ np.diag([0.02, 0.03, 0.015]) @ r_in.T, MERGE_TOL)

    # q1 hangs from the massless link "mount": its frame is re-expressed in torso's frame
    (q1,) = spec.joints
    r_mount, p_mount = rot_rpy((0.2, 0.1, -0.3)), np.array([0, 0, -0.1])
    assert (q1.parent, q1.child) == ("torso", "leg")
    assert_close(q1.origin, p_mount + r_mount @ np.array([0.05, 0, 0]), MERGE_TOL)
    assert_close(rot_rpy(q1.rpy), r_mount @ rot_rpy((0.1, 0, 0)), MERGE_TOL)
    assert_close(q1.axis, (0, 1, 0), MERGE_TOL)

    # massless leaves become points: "<joint>_link" -> joint name, otherwise the link name
    assert [(p.name, p.body) for p in spec.points] == [
        ("foot", "leg"),
        ("sensor", "torso"),
        ("toe", "torso"),
    ]
    assert_close(spec.point("foot").position, (0, 0, -0.4), MERGE_TOL)
    assert_close(
        spec.point("sensor").position, p_mount + r_mount @ np.array([0, 0.1, 0]), MERGE_TOL
    )
    assert_close(spec.point("toe").position, p_mount + r_mount @ np.array([0, 0.05, 0]), MERGE_TOL)


def test_plain_urdf_agrees_with_pinocchio(tmp_path: Path) -> None:
    """Pinocchio on the original URDF (free-flyer root at rest) vs FK of the import."""
    spec = load_spec(write_plain(tmp_path))
    # A free-flyer root makes Pinocchio count the root link's (merged) mass too.
    model = pinocchio.buildModelFromXML(PLAIN_URDF, pinocchio.JointModelFreeFlyer())
    data = model.createData()
    assert pinocchio.computeTotalMass(model) == pytest.approx(
        sum(b.mass for b in spec.bodies), abs=MASS_TOL
    )
    rng = np.random.default_rng(SEED)
    for angle in rng.uniform(-1.0, 1.0, N_RANDOM_CONFIGURATIONS):
        # free flyer at the identity (xyz, quaternion xyzw), then q1 as (cos, sin)
        q_pin = np.array([0, 0, 0, 0, 0, 0, 1, math.cos(angle), math.sin(angle)])
        pinocchio.framesForwardKinematics(model, data, q_pin)
        poses = body_poses(spec, np.array([0, 0, 0, 0, 0, 0, angle]))
        for point, frame_name in (("foot", "foot"), ("sensor", "sensor_link"), ("toe", None)):
            rot, pos = poses[spec.point(point).body]
            world = pos + rot @ np.array(spec.point(point).position)
            if frame_name is None:  # the sidecar point on "mount": compare via mount's frame
                mount = data.oMf[model.getFrameId("mount")]
                want = mount.translation + mount.rotation @ np.array([0.0, 0.05, 0.0])
            else:
                want = data.oMf[model.getFrameId(frame_name)].translation
            assert_close(world, want, FK_TOL)
        leg = data.oMf[model.getFrameId("leg")]
        assert_close(poses["leg"][0], leg.rotation, FK_TOL)
        assert_close(poses["leg"][1], leg.translation, FK_TOL)
        com = pinocchio.centerOfMass(model, data, q_pin)
        assert_close(com, center_of_mass(spec, poses), FK_TOL)


# --- errors ---------------------------------------------------------------------------------


def assert_one_line(exc: SpecError, path: Path, field: str) -> None:
    """One line that names the file at fault by its full path, then the field."""
    message = str(exc)
    assert "\n" not in message
    assert exc.source == str(path) and exc.field == field
    assert message.startswith(f"{path}: {field}: ")


def test_prismatic_joint_in_plain_tree(tmp_path: Path) -> None:
    urdf = PLAIN_URDF.replace('name="q1" type="continuous"', 'name="q1" type="prismatic"')
    with pytest.raises(SpecError) as info:
        load_spec(write_plain(tmp_path, urdf))
    assert_one_line(info.value, tmp_path / "hopper.urdf", "urdf joint 'q1'.type")
    assert "prismatic" in info.value.problem


def test_prismatic_joint_in_extended_tree(tmp_path: Path) -> None:
    text = export_urdf(make_spec("spatial"))
    text = text.replace('<joint name="kl" type="revolute">', '<joint name="kl" type="prismatic">')
    with pytest.raises(SpecError) as info:
        load_spec(write_sidecar(tmp_path, "spatial", text))
    assert_one_line(info.value, tmp_path / "robot.urdf", "urdf joint 'kl'.type")


def test_missing_urdf_file(tmp_path: Path) -> None:
    sidecar = write_plain(tmp_path, sidecar=PLAIN_SIDECAR.replace("hopper.urdf", "nowhere.urdf"))
    with pytest.raises(SpecError) as info:
        load_spec(sidecar)
    assert_one_line(info.value, tmp_path / "hopper.toml", "urdf")
    assert "nowhere.urdf" in info.value.problem


@pytest.mark.parametrize(
    ("body", "problem"),
    [("nosuch", "unknown link 'nosuch'"), ("leg", "must be 'torso', the root link")],
)
def test_bad_base_link(tmp_path: Path, body: str, problem: str) -> None:
    sidecar = PLAIN_SIDECAR.replace("[base]\n", f'[base]\nbody = "{body}"\n')
    with pytest.raises(SpecError) as info:
        load_spec(write_plain(tmp_path, sidecar=sidecar))
    assert_one_line(info.value, tmp_path / "hopper.toml", "base.body")
    assert problem in info.value.problem


def test_bad_base_link_extended(tmp_path: Path) -> None:
    sidecar = write_sidecar(tmp_path, "planar", export_urdf(make_spec("planar")))
    sidecar.write_text(sidecar.read_text().replace('body = "torso"', 'body = "nosuch"'))
    with pytest.raises(SpecError) as info:
        load_spec(sidecar)
    assert_one_line(info.value, tmp_path / "robot.toml", "base.body")


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('<origin xyz="0.05 0 0"', '<origin xyz="0.05 a 0"', "urdf joint 'q1'.origin.xyz"),
        ('<child link="leg"/>', '<child link="ghost"/>', "urdf joint 'q1'.child"),
        ('<mass value="2"/>', '<mass value="-2"/>', "urdf link 'leg'.inertial.mass"),
        ('<mass value="2"/>', '<mass value="nan"/>', "urdf link 'leg'.inertial.mass"),
        ('name="q1" type="continuous"', 'name="q1" type="hinge"', "urdf joint 'q1'.type"),
        ('<link name="foot"/>', '<link name="foot">', "xml"),
        ('"leg"', '"my-leg"', "urdf link 'my-leg'.name"),
        ('ixx="0.02"', 'ixx="0.2"', "urdf link 'leg'.inertial.inertia"),
        ('<axis xyz="0 1 0"/>', '<axis xyz="0 1 0"/><mimic joint="x"/>', "urdf joint 'q1'.mimic"),
    ],
)
def test_malformed_urdf(tmp_path: Path, old: str, new: str, field: str) -> None:
    assert old in PLAIN_URDF
    urdf = PLAIN_URDF.replace(old, new)
    with pytest.raises(SpecError) as info:
        load_spec(write_plain(tmp_path, urdf))
    assert_one_line(info.value, tmp_path / "hopper.urdf", field)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('urdf = "hopper.urdf"', 'urdf = "hopper.urdf"\nmesh_dir = "x"', "mesh_dir"),
        ("position = [0.0, 0.05, 0.0]", "position = [0.0, 0.05]", "points[0].position"),
        ('actuated = ["q1"]', 'actuated = ["q7"]', "model.actuated[0]"),
    ],
)
def test_malformed_sidecar(tmp_path: Path, old: str, new: str, field: str) -> None:
    assert old in PLAIN_SIDECAR
    with pytest.raises(SpecError) as info:
        load_spec(write_plain(tmp_path, sidecar=PLAIN_SIDECAR.replace(old, new)))
    assert_one_line(info.value, tmp_path / "hopper.toml", field)


def test_extended_urdf_with_wrong_dimension(tmp_path: Path) -> None:
    sidecar = write_sidecar(tmp_path, "planar", export_urdf(make_spec("planar")))
    sidecar.write_text(sidecar.read_text().replace("dimension = 2", "dimension = 3"))
    with pytest.raises(SpecError) as info:
        load_spec(sidecar)
    assert_one_line(info.value, tmp_path / "robot.toml", "model.dimension")


def test_export_rejects_name_clash() -> None:
    tree = PLANAR_TREE.replace('"leg2"', '"head_frame"')  # point "head" -> link head_frame
    spec = parse_spec(PLANAR_MODEL + tree + PLANAR_DOMAINS)
    with pytest.raises(SpecError) as info:
        export_urdf(spec)
    assert "head_frame" in str(info.value) and "\n" not in str(info.value)


# --- the built-in descriptions ---------------------------------------------------------------

BUILTIN = sorted(
    p.name for p in resources.files("modelgen.models").iterdir() if p.name.endswith(".toml")
)


def builtin_spec(name: str) -> RobotSpec:
    return parse_spec(resources.files("modelgen.models").joinpath(name).read_text(), name)


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_export(name: str) -> None:
    spec = builtin_spec(name)
    text = export_urdf(spec)
    model = pinocchio.buildModelFromXML(text)
    q_e = list(EXTENDED_BASE_JOINTS[spec.dimension]) + list(spec.coordinates)
    assert model.nq == spec.n_qe
    assert sorted(model.names[1:]) == sorted(q_e)
    pinocchio_order = list(model.names)[1:]
    assert ("Pinocchio orders its coordinates differently" in text) == (pinocchio_order != q_e)
    total = sum(b.mass for b in spec.bodies)
    assert pinocchio.computeTotalMass(model) == pytest.approx(total, abs=MASS_TOL)
    check_kinematics(spec, same_order=pinocchio_order == q_e)


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_round_trip(tmp_path: Path, name: str) -> None:
    spec = builtin_spec(name)
    (tmp_path / "robot.urdf").write_text(export_urdf(spec))
    raw = tomllib.loads(spec.source_text)
    for key in ("bodies", "joints", "points", "point_masses"):
        raw.pop(key, None)
    back = spec_from_urdf_sidecar({"urdf": "robot.urdf", **raw}, name, tmp_path, "")
    assert_same_tree(back, spec)
