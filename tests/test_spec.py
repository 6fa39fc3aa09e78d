"""Validation of robot descriptions: each error is one line naming file, field, problem."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

import modelgen.spec
from modelgen.build import builtin_models
from modelgen.errors import SpecError
from modelgen.loader import load_spec
from modelgen.spec import parse_spec

FIVELINK = builtin_models()["fivelink"].read_text()
BIPED3D = builtin_models()["biped3d"].read_text()


def _error(text: str) -> str:
    with pytest.raises(SpecError) as info:
        parse_spec(text, source="robot.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("robot.toml: ")
    return message


@pytest.mark.parametrize(
    ("old", "new", "field", "problem"),
    [
        ("mass = 12.0", "mass = -12.0", "bodies[0].mass", ">= 0"),
        ('name = "fivelink"', 'name = "five-link"', "model.name", "identifier"),
        ("dimension = 2", "dimension = 4", "model.dimension", "2 or 3"),
        ('parent = "torso"', 'parent = "pelvis"', "joints[0].parent", "unknown body"),
        ('stance = "foot1"', 'stance = "toe"', "domains[0].stance", "unknown point"),
        ('next = "stance"', 'next = "flight"', "domains[0].next", "unknown domain"),
        ('qH1 = "qH2"', 'qH1 = "qH2*qK2"', "relabel.qH1", "linear"),
        ('qH1 = "qH2"', 'qH1 = "qK2"', "relabel", "singular"),
        ("actuated = [", 'actuated = ["qX", ', "model.actuated[0]", "not a joint"),
    ],
)
def test_malformed_fivelink(old: str, new: str, field: str, problem: str) -> None:
    assert old in FIVELINK, old
    message = _error(FIVELINK.replace(old, new, 1))
    assert field in message and problem in message, message


def test_inertia_not_positive_semidefinite() -> None:
    text = BIPED3D.replace("inertia = [", "inertia = [-", 1)
    message = _error(text)
    assert "inertia" in message and "positive semidefinite" in message


def test_toml_syntax_error() -> None:
    assert "toml" in _error(FIVELINK + "\n[[bodies]\n")


def test_unknown_field_is_named() -> None:
    message = _error(FIVELINK.replace("[model]\n", "[model]\nmasss = 1\n", 1))
    assert "model.masss" in message and "unknown field" in message


def test_disconnected_body() -> None:
    text = FIVELINK + '\n[[bodies]]\nname = "loose"\nmass = 1.0\n'
    assert "not connected" in _error(text)


def test_builtins_validate() -> None:
    for name, path in builtin_models().items():
        spec = parse_spec(path.read_text(), source=path.name)
        assert spec.name == name


def docstring_example() -> str:
    """The complete example of the modelgen.spec docstring, dedented."""
    doc = modelgen.spec.__doc__ or ""
    block = doc.split("::\n\n", 1)[1].split("\n\n", 1)[0]
    return textwrap.dedent(block) + "\n"


def test_docstring_example_validates() -> None:
    spec = parse_spec(docstring_example(), source="example.toml")
    assert spec.name == "walker" and spec.n_q == 3 and spec.n_u == 2
    # The two point masses make the massless legs 5 kg bodies with their COM at mid-leg.
    leg = spec.body("leg1")
    assert leg.mass == 5.0 and leg.com == (0.0, 0.0, -0.5)


def test_massless_leaf_body_is_named() -> None:
    # fivelink's tibia2 carries no point; without mass or inertia its knee moves nothing.
    old = (
        'name = "tibia2"\nmass = 3.2                           # kg, identical to tibia1\n'
        "com = [0.0, 0.0, -0.24]              # m\n"
        "inertia = [0.20, 0.20, 0.0, 0.0, 0.0, 0.0]   # kg m^2\n"
    )
    assert old in FIVELINK
    text = FIVELINK.replace(old, 'name = "tibia2"\nmass = 0.0\n')
    message = _error(text)
    assert "bodies[4].mass" in message and "'tibia2'" in message and "singular" in message


def test_mass_only_on_the_joint_axis_is_singular() -> None:
    # A leaf body whose only mass is a point mass at its joint: the joint still moves nothing.
    text = BIPED3D + '\n[[bodies]]\nname = "bob"\nmass = 0.0\n'
    text += '[[point_masses]]\nbody = "bob"\nmass = 1.0\nposition = [0.0, 0.0, 0.0]\n'
    text += '[[joints]]\nname = "qbob"\nparent = "torso"\nchild = "bob"\naxis = [1.0, 0.0, 0.0]\n'
    text = text.replace("coordinates = [", 'coordinates = ["qbob", ', 1)
    message = _error(text)
    assert "'bob'" in message and "'qbob'" in message and "singular" in message


def test_massless_intermediate_links_are_regular() -> None:
    # biped3d's hip links have no mass; the femurs below them keep M regular.
    spec = parse_spec(BIPED3D, source="biped3d.toml")
    assert any(b.mass == 0 for b in spec.bodies)


def test_load_spec_names_the_full_path(tmp_path: Path) -> None:
    path = tmp_path / "robots" / "bad.toml"
    path.parent.mkdir()
    path.write_text(FIVELINK.replace("mass = 12.0", "mass = -12.0", 1))
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert str(info.value).startswith(f"{path}: bodies[0].mass: ")


def test_parse_spec_refuses_a_sidecar() -> None:
    assert "load it by path" in _error('urdf = "robot.urdf"\n')


def test_phase_frame_is_validated() -> None:
    """The phasing variable's frame: "world" or "heading", the latter only with a yaw."""
    heading = parse_spec(BIPED3D, source="robot.toml")
    assert {d.phase_frame for d in heading.domains} == {"heading"}
    assert {d.phase_frame for d in parse_spec(FIVELINK, "robot.toml").domains} == {"world"}
    message = _error(BIPED3D.replace('phase_frame = "heading"', 'phase_frame = "body"', 1))
    assert "domains[0].phase_frame" in message and "world, heading" in message
    planar = FIVELINK.replace('next = "stance"', 'next = "stance"\nphase_frame = "heading"', 1)
    assert "base yaw angle" in _error(planar)
