"""URDF + TOML sidecar import (URDF -> spec).

Why one long module: it is one conversion, a URDF tree into the tables of
:mod:`modelgen.spec`. The XML readers, the base-chain detection and the tree walk share
the private URDF types and name URDF fields in their errors; split, they would only
export those internals to each other.

:func:`spec_from_urdf_sidecar`, reached through :func:`modelgen.loader.load_spec` when a TOML
file has a top-level ``urdf`` key, reads a *sidecar*: a TOML file naming the
URDF and adding what a URDF lacks::

    urdf = "biped.urdf"                 # relative to the sidecar's directory
    [model]                             # as in modelgen.spec; name defaults to the URDF's
    name = "biped"                      # robot name, coordinates to the base angles then
    dimension = 3                       # the revolute joints in Pinocchio's order
    actuated = ["hl1", "hl2", "kl", "hr1", "hr2", "kr"]
    [base]                              # optional for an extended URDF (read from it)
    body = "pelvis"                     # default: the root link of a plain URDF
    coordinates = [{ name = "yaw", axis = "z" }, { name = "pitch", axis = "y" },
                   { name = "roll", axis = "x" }]
    [[points]]                          # extra points; body may be any URDF link
    name = "toe"
    body = "shin_l"
    position = [0.0, 0.05, -0.4]
    [[domains]]                         # and [symmetry], as in modelgen.spec
    ...

The URDF is either a plain robot tree whose root link is the base body, or an extended
URDF as written by :func:`modelgen.urdf_export.export_urdf` (root link ``world``, then the
``base_*`` prismatic joints and the base rotations, which are skipped). In the robot
tree, ``revolute`` and ``continuous`` joints become :class:`~modelgen.spec.Joint` s
(limits are ignored); a ``fixed`` joint to a massless leaf link becomes a
:class:`~modelgen.spec.Point` at the joint origin (named after the joint when the link is
``<joint>_frame``, as written by the export, or ``<joint>_link``, else after the link);
any other fixed child link is merged into its parent body (mass, COM and inertia by the
parallel-axis theorem; the joints below it are re-expressed in the parent's frame). Other
joint types, and mimic joints, are rejected. The result is validated by the same rules as
a TOML description; errors in URDF content name the URDF file (its full path) and a field
like ``urdf joint 'knee'.type``.
A root link named ``world`` always means an extended URDF.

Units are the URDF's and the spec's: metres, kilograms, kg m^2, radians.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.errors import SpecError
from modelgen.spec import RobotSpec, SpecParser, rpy_matrix
from modelgen.urdf_export import EXTENDED_BASE_JOINTS, POINT_LINK_SUFFIX, WORLD_LINK

__all__ = ["spec_from_urdf_sidecar"]

_SIDECAR_KEYS = {"urdf", "model", "base", "points", "domains", "symmetry"}
_TREE_KINDS = ("revolute", "continuous", "fixed")
_KNOWN_KINDS = {"revolute", "continuous", "prismatic", "fixed", "floating", "planar"}
_ZERO3 = (0.0, 0.0, 0.0)


@dataclass
class _Inertial:
    """Mass (kg), COM (m) and inertia about the COM (kg m^2), all in the link frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    raw_com: tuple[float, float, float]
    raw_inertia: tuple[float, float, float, float, float, float] | None
    """Ixx Iyy Izz Ixy Ixz Iyz exactly as written when the inertial frame has rpy = 0."""

    def is_zero(self) -> bool:
        return self.mass == 0 and not self.com.any() and not self.inertia.any()


@dataclass
class _Link:
    name: str
    inertial: _Inertial | None

    def massless(self) -> bool:
        return self.inertial is None or self.inertial.is_zero()


@dataclass
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    mimic: bool


@dataclass
class _Urdf:
    """A parsed URDF: links and joints in document order, checked to form one tree."""

    source: str
    name: str
    links: dict[str, _Link]
    joints: list[_Joint]
    root: str = ""
    parent_joint: dict[str, _Joint] = field(default_factory=dict)
    children: dict[str, list[_Joint]] = field(default_factory=dict)

    def fail(self, field_: str, problem: str) -> SpecError:
        return SpecError(self.source, field_, problem)


@dataclass
class _Pose:
    """Pose of a link in the frame of the body it is merged into (rotation, position)."""

    rot: np.ndarray
    pos: np.ndarray

    def compose(self, xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> _Pose:
        return _Pose(self.rot @ rpy_matrix(rpy), self.pos + self.rot @ np.array(xyz))


def spec_from_urdf_sidecar(
    raw: dict[str, Any], source: str, base_dir: Path, text: str
) -> RobotSpec:
    """Build a robot description from a TOML sidecar and the URDF it names.

    Args:
        raw: The parsed sidecar TOML (top-level keys ``urdf``, ``model``, ``base``,
            ``points``, ``domains``, ``symmetry``; see the module docstring).
        source: Path of the sidecar file, used in error messages.
        base_dir: Directory of the sidecar; the ``urdf`` path is relative to it.
        text: The sidecar's text. ``RobotSpec.source_text`` is this text followed by the
            URDF's text as TOML comment lines, so it stays valid TOML and any hash of it
            changes with either file.

    Returns:
        The validated description; bodies, joints and URDF-derived points follow the
        document order of the URDF, the sidecar's extra points come last.

    Raises:
        SpecError: One line naming the file (the sidecar, or the URDF for problems in its
            content), the field (e.g. ``urdf``, ``base.body``, ``urdf joint 'knee'.type``)
            and the problem.
    """
    for key in raw:
        if key not in _SIDECAR_KEYS:
            raise SpecError(
                source, key, f"unknown field (allowed: {', '.join(sorted(_SIDECAR_KEYS))})"
            )
    rel = raw.get("urdf")
    if not isinstance(rel, str) or not rel:
        raise SpecError(source, "urdf", f"must be the path of a URDF file, got {rel!r}")
    path = base_dir / rel
    try:
        urdf_text = path.read_text()
    except OSError as exc:
        raise SpecError(source, "urdf", f"cannot read {rel!r}: {exc.strerror}") from None
    urdf = _read_urdf(urdf_text, str(path))

    model = raw.get("model")
    base = raw.get("base", {})
    if not isinstance(base, dict):
        raise SpecError(source, "base", "must be a table")
    base = dict(base)
    rotations: list[dict[str, str]] | None = None
    if urdf.root == WORLD_LINK:
        dimension, rotations, base_body = _base_chain(urdf)
        declared = model.get("dimension") if isinstance(model, dict) else None
        if declared in (2, 3) and declared != dimension:
            joints = list(EXTENDED_BASE_JOINTS[dimension])
            raise SpecError(
                source, "model.dimension", f"is {declared} but {rel} has the base joints {joints}"
            )
        if isinstance(model, dict) and "dimension" not in model:
            model = {**model, "dimension": dimension}
        if "coordinates" in base and base["coordinates"] != rotations:
            raise SpecError(
                source,
                "base.coordinates",
                f"does not match the base rotations of {rel}: {rotations}",
            )
        base["coordinates"] = rotations
        if base.setdefault("body", base_body) != base_body:
            _unknown_link(urdf, base["body"], source)
            raise SpecError(
                source,
                "base.body",
                f"must be {base_body!r}, the child of the last base rotation joint in {rel}",
            )
    else:
        base_body = urdf.root
        if base.setdefault("body", base_body) != base_body:
            _unknown_link(urdf, base["body"], source)
            raise SpecError(source, "base.body", f"must be {base_body!r}, the root link of {rel}")
        value = base.get("coordinates")
        if isinstance(value, list) and all(
            isinstance(r, dict) and isinstance(r.get("name"), str) for r in value
        ):
            rotations = value

    tree = _RobotTree(urdf, base_body)
    extra_points = raw.get("points", [])
    if not isinstance(extra_points, list) or not all(isinstance(p, dict) for p in extra_points):
        raise SpecError(source, "points", "must be an array of tables [[points]]")

    if isinstance(model, dict):
        model = dict(model)
        model.setdefault("name", urdf.name)
        if rotations is not None:
            model.setdefault("coordinates", [r["name"] for r in rotations] + tree.pinocchio_order())
    spec_raw: dict[str, Any] = {
        "model": model,
        "base": base,
        "bodies": tree.bodies,
        "joints": tree.joints,
        "points": tree.points + [tree.move_point(p) for p in extra_points],
    }
    if model is None:
        del spec_raw["model"]
    for key in ("domains", "symmetry"):
        if key in raw:
            spec_raw[key] = raw[key]
    # The URDF text rides along as TOML comments so that content hashes of the
    # description (modelgen.hashing) change when the URDF does.
    comment = "".join(f"# {line}\n" for line in urdf_text.splitlines())
    header = f"# --- {rel} (URDF, appended by modelgen.urdf_import) ---"
    full_text = f"{text.rstrip()}\n\n{header}\n{comment}"
    try:
        return SpecParser(source).robot(spec_raw, full_text)
    except SpecError as exc:
        raise tree.translate(exc, source) from None


def _unknown_link(urdf: _Urdf, name: Any, source: str) -> None:
    if not isinstance(name, str) or not name:
        raise SpecError(source, "base.body", f"must be a non-empty string, got {name!r}")
    if name not in urdf.links:
        raise SpecError(source, "base.body", f"unknown link {name!r} (not in {urdf.source})")


def _read_urdf(text: str, source: str) -> _Urdf:
    """Parse the URDF text into links and joints and check that they form one tree."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise SpecError(source, "xml", _one_line(str(exc))) from None
    if root.tag != "robot":
        raise SpecError(source, "robot", f"the root element must be <robot>, got <{root.tag}>")
    urdf = _Urdf(source, root.get("name", ""), {}, [])
    for i, el in enumerate(root.findall("link")):
        name = el.get("name")
        if not name:
            raise urdf.fail(f"urdf link[{i}].name", "missing")
        if name in urdf.links:
            raise urdf.fail(f"urdf link {name!r}", "defined twice")
        urdf.links[name] = _Link(name, _read_inertial(urdf, el, f"urdf link {name!r}"))
    names: set[str] = set()
    for i, el in enumerate(root.findall("joint")):
        name = el.get("name")
        if not name:
            raise urdf.fail(f"urdf joint[{i}].name", "missing")
        where = f"urdf joint {name!r}"
        if name in names:
            raise urdf.fail(where, "defined twice")
        names.add(name)
        kind = el.get("type")
        if kind not in _KNOWN_KINDS:
            known = ", ".join(sorted(_KNOWN_KINDS))
            raise urdf.fail(where + ".type", f"unknown joint type {kind!r} (URDF: {known})")
        ends = []
        for key in ("parent", "child"):
            tag = el.find(key)
            link = tag.get("link") if tag is not None else None
            if not link:
                raise urdf.fail(f"{where}.{key}", "missing <" + key + ' link="..."/>')
            if link not in urdf.links:
                raise urdf.fail(f"{where}.{key}", f"unknown link {link!r}")
            ends.append(link)
        origin = el.find("origin")
        xyz = _vec3(urdf, origin, "xyz", f"{where}.origin.xyz")
        rpy = _vec3(urdf, origin, "rpy", f"{where}.origin.rpy")
        axis = _vec3(urdf, el.find("axis"), "xyz", f"{where}.axis.xyz", (1.0, 0.0, 0.0))
        joint = _Joint(name, kind, ends[0], ends[1], xyz, rpy, axis, el.find("mimic") is not None)
        if joint.child in urdf.parent_joint:
            other = urdf.parent_joint[joint.child].name
            raise urdf.fail(
                f"{where}.child", f"link {joint.child!r} already has the parent joint {other!r}"
            )
        urdf.parent_joint[joint.child] = joint
        urdf.children.setdefault(joint.parent, []).append(joint)
        urdf.joints.append(joint)
    if not urdf.links:
        raise urdf.fail("urdf links", "the URDF has no <link>")
    roots = [n for n in urdf.links if n not in urdf.parent_joint]
    if len(roots) != 1:
        raise urdf.fail("urdf links", f"the links must form one tree, found the roots {roots}")
    urdf.root = roots[0]
    reached = {urdf.root}
    stack = [urdf.root]
    while stack:
        for j in urdf.children.get(stack.pop(), []):
            reached.add(j.child)
            stack.append(j.child)
    unreached = [n for n in urdf.links if n not in reached]
    if unreached:
        raise urdf.fail("urdf joints", f"the joints form a cycle through the links {unreached}")
    return urdf


def _read_inertial(urdf: _Urdf, link: ET.Element, where: str) -> _Inertial | None:
    el = link.find("inertial")
    if el is None:
        return None
    where += ".inertial"
    origin = el.find("origin")
    xyz = _vec3(urdf, origin, "xyz", where + ".origin.xyz")
    rpy = _vec3(urdf, origin, "rpy", where + ".origin.rpy")
    mass_el = el.find("mass")
    if mass_el is None:
        raise urdf.fail(where + ".mass", 'missing <mass value="..."/>')
    (mass,) = _floats(urdf, mass_el, "value", where + ".mass", None, 1)
    if mass < 0:
        raise urdf.fail(where + ".mass", f"must be >= 0, got {mass}")
    inertia_el = el.find("inertia")
    if inertia_el is None:
        raise urdf.fail(where + ".inertia", "missing <inertia ixx ixy ixz iyy iyz izz/>")
    keys = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")
    values = [_floats(urdf, inertia_el, k, f"{where}.inertia.{k}", None, 1)[0] for k in keys]
    ixx, iyy, izz, ixy, ixz, iyz = values
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    exact = None
    if any(rpy):
        rot = rpy_matrix(rpy)
        tensor = rot @ tensor @ rot.T
    else:
        exact = (ixx, iyy, izz, ixy, ixz, iyz)
    return _Inertial(mass, np.array(xyz), tensor, xyz, exact)


def _vec3(
    urdf: _Urdf,
    el: ET.Element | None,
    key: str,
    where: str,
    default: tuple[float, float, float] = _ZERO3,
) -> tuple[float, float, float]:
    """Read a 3-vector attribute (``xyz``, ``rpy``), ``default`` when absent."""
    x, y, z = _floats(urdf, el, key, where, default)
    return (x, y, z)


def _floats(
    urdf: _Urdf,
    el: ET.Element | None,
    key: str,
    where: str,
    default: tuple[float, float, float] | None,
    n: int = 3,
) -> tuple[float, ...]:
    """Read ``n`` finite numbers from the attribute ``key`` of ``el``."""
    text = el.get(key) if el is not None else None
    if text is None:
        if default is None:
            raise urdf.fail(where, "missing")
        return default
    parts = text.split()
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        what = "a finite number" if n == 1 else f"{n} finite numbers"
        raise urdf.fail(where, f"must be {what}, got {text!r}")
    return values


def _base_chain(urdf: _Urdf) -> tuple[int, list[dict[str, str]], str]:
    """Check the base chain of an extended URDF; return dimension, rotations, base link."""

    def only_child(link: str) -> _Joint:
        kids = urdf.children.get(link, [])
        if not urdf.links[link].massless():
            raise urdf.fail(f"urdf link {link!r}", "a link of the base chain must be massless")
        if len(kids) != 1:
            raise urdf.fail(
                f"urdf link {link!r}",
                f"a link of the base chain must have one child joint, got {len(kids)}",
            )
        return kids[0]

    def check_origin(j: _Joint) -> None:
        if any(j.xyz) or any(j.rpy):
            raise urdf.fail(f"urdf joint {j.name!r}.origin", "a base joint must have a zero origin")

    joint = only_child(WORLD_LINK)
    translations: list[_Joint] = []
    while joint.kind == "prismatic":
        translations.append(joint)
        joint = only_child(joint.child)
    names = tuple(j.name for j in translations)
    dimension = {v: k for k, v in EXTENDED_BASE_JOINTS.items()}.get(names)
    if dimension is None:
        expected = " or ".join(", ".join(v) for v in EXTENDED_BASE_JOINTS.values())
        bad = translations[len(translations) - 1] if translations else joint
        raise urdf.fail(
            f"urdf joint {bad.name!r}",
            f"a URDF rooted at {WORLD_LINK!r} must start with the prismatic joints {expected}, "
            f"got {list(names)} then a {joint.kind} joint",
        )
    letters = {
        v: k for k, v in (("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0)), ("z", (0.0, 0.0, 1.0)))
    }
    for j in translations:
        check_origin(j)
        if letters.get(j.axis) != j.name[-1]:
            raise urdf.fail(
                f"urdf joint {j.name!r}.axis.xyz", f"must be the world {j.name[-1]} axis"
            )
    rotations = []
    for k in range(1 if dimension == 2 else 3):
        if k:
            joint = only_child(joint.child)
        if joint.kind not in ("revolute", "continuous"):
            raise urdf.fail(
                f"urdf joint {joint.name!r}.type",
                f"base rotation {k + 1} must be a revolute joint, got {joint.kind!r}",
            )
        check_origin(joint)
        axis = letters.get(joint.axis)
        if axis is None:
            raise urdf.fail(
                f"urdf joint {joint.name!r}.axis.xyz",
                "a base rotation turns about a world axis (1 0 0, 0 1 0 or 0 0 1), "
                f"got {joint.axis}",
            )
        rotations.append({"name": joint.name, "axis": axis})
    return dimension, rotations, joint.child


class _RobotTree:
    """The robot tree below the base link, converted to the raw tables of ``_Parser``."""

    def __init__(self, urdf: _Urdf, base: str) -> None:
        self.urdf = urdf
        self.base = base
        # Each link of the tree is merged into a body (`rep`) at a pose (None: the body).
        self.rep: dict[str, str] = {base: base}
        self.pose: dict[str, _Pose | None] = {base: None}
        merged: dict[str, list[_Inertial]] = {}
        point_of: dict[str, dict[str, Any]] = {}
        moved_joint: dict[str, dict[str, Any]] = {}
        self.point_joints: list[str] = []
        stack = [base]
        while stack:
            parent = stack.pop()
            for j in self.urdf.children.get(parent, []):
                stack.append(j.child)
                moved_joint[j.name] = self._convert(j, merged, point_of)
        in_tree = set(self.rep)
        self.bodies: list[dict[str, Any]] = []
        for link in urdf.links.values():
            if link.name in in_tree and self.rep[link.name] == link.name:
                self.bodies.append(self._body(link, merged.get(link.name, [])))
        self.joints: list[dict[str, Any]] = []
        self.points: list[dict[str, Any]] = []
        for j in urdf.joints:
            if j.name in point_of:
                self.points.append(point_of[j.name])
                self.point_joints.append(j.name)
            elif j.name in moved_joint and moved_joint[j.name]:
                self.joints.append(moved_joint[j.name])

    def _convert(
        self, j: _Joint, merged: dict[str, list[_Inertial]], point_of: dict[str, dict[str, Any]]
    ) -> dict[str, Any]:
        """Record the child of ``j``; return the raw joint table (empty for fixed joints)."""
        where = f"urdf joint {j.name!r}"
        if j.kind not in _TREE_KINDS:
            raise self.urdf.fail(
                where + ".type",
                f"type {j.kind!r} is not supported in the robot tree "
                "(only revolute, continuous and fixed)",
            )
        if j.mimic:
            raise self.urdf.fail(where + ".mimic", "mimic joints are not supported")
        rep = self.rep[j.parent]
        pose = self.pose[j.parent]
        if j.kind == "fixed":
            self.rep[j.child] = rep
            child_pose = (pose or _Pose(np.eye(3), np.zeros(3))).compose(j.xyz, j.rpy)
            self.pose[j.child] = child_pose
            child = self.urdf.links[j.child]
            if child.massless() and not self.urdf.children.get(j.child):
                named_after_joint = j.child in (j.name + POINT_LINK_SUFFIX, j.name + "_link")
                name = j.name if named_after_joint else j.child
                position = j.xyz if pose is None else _tuple(child_pose.pos)
                point_of[j.name] = {"name": name, "body": rep, "position": list(position)}
            elif child.inertial is not None:
                merged.setdefault(rep, []).append(_moved(child.inertial, child_pose))
            return {}
        self.rep[j.child] = j.child
        self.pose[j.child] = None
        if pose is None:
            xyz, rpy = j.xyz, j.rpy
        else:
            moved = pose.compose(j.xyz, j.rpy)
            xyz, rpy = _tuple(moved.pos), _rpy_of(moved.rot)
        return {
            "name": j.name,
            "parent": rep,
            "child": j.child,
            "origin": list(xyz),
            "rpy": list(rpy),
            "axis": list(j.axis),
        }

    def _body(self, link: _Link, merged: list[_Inertial]) -> dict[str, Any]:
        own = link.inertial
        if not merged:
            if own is None:
                return {"name": link.name, "mass": 0.0}
            if own.raw_inertia is not None:
                inertia = list(own.raw_inertia)
            else:
                inertia = _six(own.inertia)
            return {
                "name": link.name,
                "mass": own.mass,
                "com": list(own.raw_com),
                "inertia": inertia,
            }
        parts = ([own] if own is not None else []) + merged
        mass = sum(p.mass for p in parts)
        if mass > 0:
            com = sum((p.mass * p.com for p in parts), np.zeros(3)) / mass
        else:
            com = parts[0].com
        tensor = np.zeros((3, 3))
        for p in parts:
            d = p.com - com
            tensor += p.inertia + p.mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
        return {"name": link.name, "mass": mass, "com": list(_tuple(com)), "inertia": _six(tensor)}

    def pinocchio_order(self) -> list[str]:
        """List the revolute joints in Pinocchio's order (depth first, children by name)."""
        order: list[str] = []

        def visit(link: str) -> None:
            for j in sorted(self.urdf.children.get(link, []), key=lambda j: j.name):
                if j.kind in ("revolute", "continuous"):
                    order.append(j.name)
                visit(j.child)

        visit(self.base)
        return order

    def move_point(self, p: dict[str, Any]) -> dict[str, Any]:
        """Re-express a sidecar point on a merged link on the body it is merged into."""
        body = p.get("body")
        position = p.get("position", None)
        if not isinstance(body, str) or body not in self.rep or self.rep[body] == body:
            return p
        pose = self.pose[body]
        if pose is None:
            return p
        if (
            isinstance(position, list)
            and len(position) == 3
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in position)
        ):
            position = list(_tuple(pose.pos + pose.rot @ np.array(position, dtype=float)))
        return {**p, "body": self.rep[body], "position": position}

    def translate(self, exc: SpecError, source: str) -> SpecError:
        """Rename a validation error about URDF-derived tables to the URDF's terms."""
        match = re.fullmatch(r"(bodies|joints|points)\[(\d+)\](.*)", exc.field)
        n_points = len(self.points)
        if match is None:
            renamed = {"bodies": "urdf links", "joints": "urdf joints"}
            if exc.field in renamed:
                return SpecError(self.urdf.source, renamed[exc.field], exc.problem)
            return exc
        table, index, rest = match.group(1), int(match.group(2)), match.group(3)
        if table == "bodies":
            rest = {
                ".mass": ".inertial.mass",
                ".com": ".inertial.origin.xyz",
                ".inertia": ".inertial.inertia",
            }.get(rest, rest)
            name = self.bodies[index]["name"]
            return SpecError(self.urdf.source, f"urdf link {name!r}{rest}", exc.problem)
        if table == "joints":
            rest = {".origin": ".origin.xyz", ".rpy": ".origin.rpy", ".axis": ".axis.xyz"}.get(
                rest, rest
            )
            name = self.joints[index]["name"]
            return SpecError(self.urdf.source, f"urdf joint {name!r}{rest}", exc.problem)
        if index < n_points:
            rest = {".position": ".origin.xyz"}.get(rest, rest)
            name = self.point_joints[index]
            return SpecError(self.urdf.source, f"urdf joint {name!r}{rest}", exc.problem)
        return SpecError(source, f"points[{index - n_points}]{rest}", exc.problem)


def _moved(inertial: _Inertial, pose: _Pose) -> _Inertial:
    """Express the inertial of a merged link in the frame of the body it joins."""
    com = pose.pos + pose.rot @ inertial.com
    tensor = pose.rot @ inertial.inertia @ pose.rot.T
    return _Inertial(inertial.mass, com, tensor, _tuple(com), None)


def _rpy_of(rot: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a rotation matrix, the inverse of :func:`_rpy_matrix`."""
    pitch = math.atan2(-rot[2, 0], math.hypot(rot[0, 0], rot[1, 0]))
    if math.hypot(rot[0, 0], rot[1, 0]) < 1e-12:  # gimbal lock: pitch = +-pi/2, take yaw = 0
        roll = math.atan2(-rot[1, 2], rot[1, 1])
        yaw = 0.0
    else:
        roll = math.atan2(rot[2, 1], rot[2, 2])
        yaw = math.atan2(rot[1, 0], rot[0, 0])
    return _tuple((roll, pitch, yaw))


def _tuple(v: Any) -> tuple[float, float, float]:
    """Three floats; round-off below 1e-15 is set to zero (keeps planar rpy exactly 0)."""
    return tuple(0.0 if abs(float(x)) < 1e-15 else float(x) for x in v)  # type: ignore[return-value]


def _six(t: np.ndarray) -> list[float]:
    """Ixx Iyy Izz Ixy Ixz Iyz of a symmetric tensor (symmetrized against round-off)."""
    s = (t + t.T) / 2
    return [
        float(s[0, 0]),
        float(s[1, 1]),
        float(s[2, 2]),
        float(s[0, 1]),
        float(s[0, 2]),
        float(s[1, 2]),
    ]


def _one_line(text: str) -> str:
    return " ".join(text.split())
