"""Robot descriptions: the TOML format, its typed model and its validation.

Why one long module: this docstring is the format's reference and the code below is its
only implementation; every rule stated here (including the mass-matrix check, which
needs the numeric kinematics at the end) is enforced in the same file.

A description is a kinematic tree of rigid bodies joined by revolute joints, rooted at a
*base* body whose orientation is given by absolute angles, plus named body points (feet,
hips), the walking domains and the left/right symmetry. Frames: world ``z`` is up and
the robot walks along ``+y`` (as in the paper, section 6.1); planar models
(``dimension = 2``) move in the sagittal ``y``-``z`` plane and rotate about ``x``.

Slope convention: the world frame is attached to the ground. On a slope, ``z`` is the
slope *normal* and ``y`` runs along the slope, so absolute angles (the base angles) are
measured from the slope normal, not from the true vertical, and the guard is the swing
foot's height above the slope plane. The slope enters only through gravity, which is
tilted: ``g_world = gravity * (0, sin(slope), -cos(slope))``; ``slope > 0`` is downhill
along ``+y``. ``model.slope`` is the default of the runtime parameter ``p = (slope,)``.

A complete example (a planar walker: torso, two massless legs with point masses)::

    [model]
    name = "walker"                 # a Python identifier: the package name
    dimension = 2                   # 2: sagittal plane, 3: spatial
    gravity = 9.81                  # m/s^2
    slope = 0.0                     # default ground slope, rad (> 0: downhill along +y)
    coordinates = ["qT", "q1", "q2"]   # order of q: base angles and joints, each once
    actuated = ["q1", "q2"]            # order of u: actuated joints
    [base]
    body = "torso"
    coordinates = [{ name = "qT", axis = "x" }]    # R_base = R_a1(q_a1) R_a2(q_a2) ...
    [[bodies]]
    name = "torso"
    mass = 10.0                     # kg, >= 0
    com = [0.0, 0.0, 0.5]           # m, body frame (default: the frame origin)
    inertia = [0.2, 0.2, 0.0, 0.0, 0.0, 0.0]   # Ixx Iyy Izz Ixy Ixz Iyz about the COM,
                                    # kg m^2; positive semidefinite, triangle inequality
    [[bodies]]
    name = "leg1"
    mass = 0.0                      # massless rod: its mass is the point mass below
    [[bodies]]
    name = "leg2"
    mass = 0.0
    [[point_masses]]                # a point mass lumped onto a body: merged into the
    body = "leg1"                   # body's mass, COM and inertia (parallel-axis theorem)
    mass = 5.0                      # kg, > 0
    position = [0.0, 0.0, -0.5]     # m, body frame
    [[point_masses]]
    body = "leg2"
    mass = 5.0
    position = [0.0, 0.0, -0.5]
    [[joints]]
    name = "q1"                     # the joint's generalized coordinate (rad)
    parent = "torso"
    child = "leg1"
    origin = [0.0, 0.0, 0.0]        # joint position in the parent frame, m (default 0)
    rpy = [0.0, 0.0, 0.0]           # fixed roll-pitch-yaw of the joint frame, rad (default 0)
    axis = [1.0, 0.0, 0.0]          # unit axis in the joint frame
    [[joints]]
    name = "q2"
    parent = "torso"
    child = "leg2"
    axis = [1.0, 0.0, 0.0]
    [[points]]
    name = "foot1"
    body = "leg1"
    position = [0.0, 0.0, -1.0]     # m, body frame
    [[points]]
    name = "foot2"
    body = "leg2"
    position = [0.0, 0.0, -1.0]
    [[points]]
    name = "hip"
    body = "torso"
    position = [0.0, 0.0, 0.0]
    [[domains]]
    name = "stance"
    stance = "foot1"                # pinned contact point
    swing = "foot2"                 # its height above the ground is the guard
    hip = "hip"                     # phasing: virtual leg foot->hip in the sagittal plane
    next = "stance"                 # the domains form one cycle through ``next``
    [domains.relabel]               # coordinates after the impact, in terms of before;
    q1 = "q2"                       # linear, invertible; unlisted ones map to themselves
    q2 = "q1"

Optional: ``model.title``, ``model.sources`` (list of strings), ``model.sketch`` and
``model.conventions`` (text copied into the generated package's docstring), a
``[symmetry]`` table (a linear coordinate map like ``relabel``: the left/right mirror),
and per domain ``phase_frame = "world" | "heading"`` (default ``"world"``): the frame in
which the virtual leg of the phasing variable is measured. ``"heading"`` (3D models with a
base yaw, axis ``z``) rotates it by ``Rz(-yaw)`` first, so tau does not depend on the
heading (the precondition of the paper's Proposition 1, stability modulo yaw).

Validation rejects, with one :class:`~modelgen.errors.SpecError` line naming the file and
the field, anything malformed, and also a mass distribution whose mass matrix is
singular: a joint that moves no mass or inertia (e.g. a massless leaf body), named by its
body. A massless body between two joints (the links of a two-axis hip) is fine as long
as mass hangs below it.

All lengths are metres, masses kilograms, angles radians. Load a file with
:func:`modelgen.loader.load_spec`, which also reads URDF + sidecar descriptions
(:mod:`modelgen.urdf_import`); :func:`parse_spec` parses TOML text.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy

from modelgen.errors import SpecError

__all__ = [
    "Body",
    "Joint",
    "Point",
    "BaseRotation",
    "Domain",
    "RobotSpec",
    "SpecParser",
    "axis_vector",
    "parse_spec",
    "read_toml",
    "rpy_matrix",
]

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
#: Frames of the phasing variable's virtual leg (see :class:`Domain`).
PHASE_FRAMES = ("world", "heading")


@dataclass(frozen=True)
class Body:
    """A rigid body: mass (kg), COM (m, body frame), inertia about the COM (kg m^2)."""

    name: str
    mass: float
    com: Vec3
    inertia: Mat3


@dataclass(frozen=True)
class Joint:
    """A revolute joint; its angle is the generalized coordinate ``name`` (rad).

    The child frame is ``parent * Trans(origin) * Rot_rpy(rpy) * Rot(axis, q)`` with the
    URDF conventions: ``origin`` in metres in the parent frame, ``rpy`` fixed roll-pitch-yaw
    (rad), ``axis`` a unit vector in the joint frame.
    """

    name: str
    parent: str
    child: str
    origin: Vec3
    rpy: Vec3
    axis: Vec3


@dataclass(frozen=True)
class Point:
    """A named point fixed on a body (m, body frame): feet, hips."""

    name: str
    body: str
    position: Vec3


@dataclass(frozen=True)
class BaseRotation:
    """One absolute orientation angle of the base body about a world-aligned axis."""

    name: str
    axis: str


@dataclass(frozen=True)
class Domain:
    """A continuous phase: ``stance`` pinned, ends when ``swing`` touches the ground.

    ``relabel`` is the n x n matrix ``R`` with ``q+ = R q-`` (and ``dq+ = R dq-``) applied
    after the impact into ``next``; the identity when the coordinates keep their meaning.
    ``phase_frame`` is the frame in which the virtual leg (stance foot -> ``hip``) of the
    phasing variable is measured: ``"world"`` (its angle in the world y-z plane) or
    ``"heading"`` (3D only: the leg rotated by ``Rz(-yaw)`` first, so that tau does not
    depend on the base yaw, as Proposition 1 of the paper needs).
    """

    name: str
    stance: str
    swing: str
    hip: str
    next: str
    relabel: tuple[tuple[float, ...], ...]
    phase_frame: str = "world"


@dataclass(frozen=True)
class RobotSpec:
    """A validated robot description. See the module docstring for the format."""

    name: str
    title: str
    dimension: int
    gravity: float
    slope: float
    base_body: str
    base_rotations: tuple[BaseRotation, ...]
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    points: tuple[Point, ...]
    coordinates: tuple[str, ...]
    actuated: tuple[str, ...]
    domains: tuple[Domain, ...]
    symmetry: tuple[tuple[float, ...], ...] | None
    sources: tuple[str, ...]
    sketch: str
    conventions: str
    source_text: str

    @property
    def n_q(self) -> int:
        """Number of generalized coordinates of the pinned model."""
        return len(self.coordinates)

    @property
    def n_u(self) -> int:
        """Number of actuated joints."""
        return len(self.actuated)

    @property
    def translation_axes(self) -> tuple[str, ...]:
        """World axes of the base translation of the extended (floating) model."""
        return ("y", "z") if self.dimension == 2 else ("x", "y", "z")

    @property
    def n_qe(self) -> int:
        """Number of coordinates of the extended model: base position + q."""
        return len(self.translation_axes) + self.n_q

    def body(self, name: str) -> Body:
        """The body called ``name``."""
        return next(b for b in self.bodies if b.name == name)

    def point(self, name: str) -> Point:
        """The point called ``name``."""
        return next(p for p in self.points if p.name == name)

    def domain(self, name: str) -> Domain:
        """The domain called ``name``."""
        return next(d for d in self.domains if d.name == name)

    def contacts(self) -> tuple[str, ...]:
        """Points that are a stance or swing foot in some domain, in first-use order."""
        seen: list[str] = []
        for d in self.domains:
            for p in (d.stance, d.swing):
                if p not in seen:
                    seen.append(p)
        return tuple(seen)


def read_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text; a syntax error becomes a :class:`SpecError` naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "toml", str(exc)) from None


def parse_spec(text: str, source: str = "<spec>") -> RobotSpec:
    """Parse and validate a TOML robot description given as text.

    Args:
        text: The TOML text (see the module docstring for the format).
        source: Name used in error messages, normally the file's path.

    Raises:
        SpecError: One line naming ``source``, the field and the problem. A URDF sidecar
            (a top-level ``urdf`` key) is refused here: it names a file relative to its
            own folder, so it is loaded by path with :func:`modelgen.loader.load_spec`.
    """
    raw = read_toml(text, source)
    if "urdf" in raw:
        raise SpecError(
            source, "urdf", "a URDF sidecar: load it by path (modelgen.loader.load_spec)"
        )
    return SpecParser(source).robot(raw, text)


class SpecParser:
    """Turns parsed TOML tables into a validated RobotSpec.

    Every error is a :class:`SpecError` naming ``source`` and the field. Used by
    :func:`parse_spec` and by :mod:`modelgen.urdf_import`, which converts a URDF into the
    same tables first.

    Args:
        source: Name of the description in error messages (normally the file's path).
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, problem: str) -> SpecError:
        """The error for ``field`` of this description."""
        return SpecError(self.source, field, problem)

    # --- scalars -------------------------------------------------------------------
    def table(self, raw: dict[str, Any], key: str, where: str) -> dict[str, Any]:
        """The sub-table ``raw[key]`` (required)."""
        value = raw.get(key)
        if not isinstance(value, dict):
            raise self.fail(
                f"{where}{key}", "missing table" if value is None else "must be a table"
            )
        return value

    def tables(self, raw: dict[str, Any], key: str, *, required: bool = True) -> list[Any]:
        """The array of tables ``raw[key]`` (``[[key]]`` entries)."""
        value = raw.get(key, None)
        if value is None:
            if required:
                raise self.fail(key, "missing (needs at least one [[" + key + "]] entry)")
            return []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail(key, "must be an array of tables [[" + key + "]]")
        return value

    def string(self, raw: dict[str, Any], key: str, where: str, default: str | None = None) -> str:
        """A string field; non-empty unless it has a default."""
        value = raw.get(key, default)
        if value is None:
            raise self.fail(where + key, "missing")
        if not isinstance(value, str) or (default is None and not value):
            raise self.fail(where + key, f"must be a non-empty string, got {value!r}")
        return value

    def number(
        self, raw: dict[str, Any], key: str, where: str, default: float | None = None
    ) -> float:
        """A finite number field (int or float, not bool)."""
        value = raw.get(key, default)
        if value is None:
            raise self.fail(where + key, "missing")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where + key, f"must be a number, got {value!r}")
        number = _finite(value)
        if number is None:
            raise self.fail(where + key, f"must be finite, got {_short(value)}")
        return number

    def vector(
        self, raw: dict[str, Any], key: str, where: str, default: Vec3 | None = None
    ) -> Vec3:
        """A field of three finite numbers."""
        value = raw.get(key, default)
        if value is None:
            raise self.fail(where + key, "missing")
        if (
            not isinstance(value, list | tuple)
            or len(value) != 3
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise self.fail(where + key, f"must be a list of 3 numbers, got {value!r}")
        numbers = [_finite(v) for v in value]
        if None in numbers:
            raise self.fail(where + key, "must be finite")
        return (float(value[0]), float(value[1]), float(value[2]))

    def names(self, raw: dict[str, Any], key: str, where: str) -> tuple[str, ...]:
        """A list of non-empty names."""
        value = raw.get(key)
        if value is None:
            raise self.fail(where + key, "missing")
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise self.fail(where + key, "must be a list of names")
        return tuple(value)

    def check_unknown(self, raw: dict[str, Any], allowed: set[str], where: str) -> None:
        """Refuse keys of ``raw`` outside ``allowed``."""
        for key in raw:
            if key not in allowed:
                raise self.fail(
                    where + key, f"unknown field (allowed: {', '.join(sorted(allowed))})"
                )

    # --- the description ---------------------------------------------------------------
    def robot(self, raw: dict[str, Any], text: str) -> RobotSpec:
        """Validate the tables ``raw`` of a whole description; ``text`` is kept verbatim."""
        self.check_unknown(
            raw,
            {"model", "base", "bodies", "point_masses", "joints", "points", "symmetry", "domains"},
            "",
        )
        model = self.table(raw, "model", "")
        self.check_unknown(
            model,
            {
                "name",
                "title",
                "dimension",
                "gravity",
                "slope",
                "coordinates",
                "actuated",
                "sources",
                "sketch",
                "conventions",
            },
            "model.",
        )
        name = self.string(model, "name", "model.")
        if not name.isidentifier() or name.startswith("_"):
            raise self.fail("model.name", f"must be a Python identifier, got {name!r}")
        dimension = model.get("dimension")
        if dimension not in (2, 3):
            raise self.fail("model.dimension", f"must be 2 or 3, got {dimension!r}")
        gravity = self.number(model, "gravity", "model.", 9.81)
        if gravity <= 0:
            raise self.fail("model.gravity", f"must be > 0, got {gravity}")
        slope = self.number(model, "slope", "model.", 0.0)
        sources = model.get("sources", [])
        if not isinstance(sources, list) or not all(isinstance(s, str) for s in sources):
            raise self.fail("model.sources", "must be a list of strings")

        bodies = self.bodies(raw)
        body_names = [b.name for b in bodies]
        base = self.table(raw, "base", "")
        self.check_unknown(base, {"body", "coordinates"}, "base.")
        base_body = self.string(base, "body", "base.")
        if base_body not in body_names:
            raise self.fail("base.body", f"unknown body {base_body!r}")
        rotations = self.base_rotations(base, dimension)
        joints = self.joints(raw, body_names, base_body, dimension)
        points = self.points(raw, body_names)

        coordinate_names = [r.name for r in rotations] + [j.name for j in joints]
        self.unique(coordinate_names + body_names + [p.name for p in points], "names")
        coordinates = self.names(model, "coordinates", "model.")
        if sorted(coordinates) != sorted(coordinate_names):
            missing = sorted(set(coordinate_names) - set(coordinates))
            extra = sorted(set(coordinates) - set(coordinate_names))
            raise self.fail(
                "model.coordinates",
                f"must list each base angle and joint once (missing {missing}, unknown {extra})",
            )
        if len(set(coordinates)) != len(coordinates):
            raise self.fail("model.coordinates", "lists a coordinate twice")
        actuated = self.names(model, "actuated", "model.")
        joint_names = {j.name for j in joints}
        for i, a in enumerate(actuated):
            if a not in joint_names:
                raise self.fail(f"model.actuated[{i}]", f"{a!r} is not a joint")
        if len(set(actuated)) != len(actuated):
            raise self.fail("model.actuated", "lists a joint twice")

        symmetry = None
        if "symmetry" in raw:
            sym = self.table(raw, "symmetry", "")
            symmetry = self.linear_map(sym, coordinates, "symmetry")
        domains = self.domains(raw, coordinates, {p.name for p in points}, rotations)
        spec = RobotSpec(
            name=name,
            title=self.string(model, "title", "model.", ""),
            dimension=int(dimension),
            gravity=gravity,
            slope=slope,
            base_body=base_body,
            base_rotations=rotations,
            bodies=bodies,
            joints=joints,
            points=points,
            coordinates=coordinates,
            actuated=actuated,
            domains=domains,
            symmetry=symmetry,
            sources=tuple(sources),
            sketch=self.string(model, "sketch", "model.", ""),
            conventions=self.string(model, "conventions", "model.", ""),
            source_text=text,
        )
        self.mass_matrix(spec)
        return spec

    def mass_matrix(self, spec: RobotSpec) -> None:
        """Refuse a mass distribution that makes a domain's mass matrix singular.

        ``M(q)`` of each pinned domain is evaluated numerically at two generic
        configurations; a joint that moves no mass or inertia (a massless leaf body, or
        one whose only mass lies on the joint axis) makes it singular everywhere. The
        error names the body turned by the coordinate of the null direction that is
        nearest the base.
        """
        names = [b.name for b in spec.bodies]
        probes = [
            _Kinematics(spec, np.array([math.sin(c * (k + 1) + 0.4) for k in range(spec.n_q)]))
            for c in _PROBES
        ]
        for d in spec.domains:
            for kin in probes:
                with np.errstate(over="ignore", invalid="ignore"):  # huge numbers: see below
                    M = kin.pinned_mass_matrix(d.stance)
                if not np.all(np.isfinite(M)):
                    raise self.fail("bodies", "the mass matrix overflows (numbers too large)")
                eig, vec = np.linalg.eigh(M)
                if eig[0] > _SINGULAR_RTOL * eig[-1]:
                    break  # regular at this configuration, hence almost everywhere
            else:
                null = np.abs(vec[:, 0])
                moving = [k for k in range(spec.n_q) if null[k] > 0.1 * null.max()]
                k = min(moving, key=lambda k: (len(kin.chain[kin.body_of[k]]), k))
                body = kin.body_of[k]
                raise self.fail(
                    f"bodies[{names.index(body)}].mass",
                    f"the mass matrix of domain {d.name!r} is singular: coordinate "
                    f"{spec.coordinates[k]!r} turns body {body!r} and the bodies below it, "
                    "which have no mass or inertia off its axis "
                    "(add mass, inertia or a [[point_masses]] entry)",
                )

    def unique(self, names: list[str], field: str) -> None:
        """Refuse a name used twice among bodies, coordinates and points."""
        seen: set[str] = set()
        for n in names:
            if n in seen:
                raise self.fail(field, f"name {n!r} is used twice (bodies, coordinates, points)")
            seen.add(n)

    def bodies(self, raw: dict[str, Any]) -> tuple[Body, ...]:
        """The ``[[bodies]]`` with the ``[[point_masses]]`` merged into them."""
        parsed: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
        for i, b in enumerate(self.tables(raw, "bodies")):
            where = f"bodies[{i}]."
            self.check_unknown(b, {"name", "mass", "com", "inertia"}, where)
            name = self.string(b, "name", where)
            if not name.isidentifier():
                raise self.fail(where + "name", f"must be an identifier, got {name!r}")
            if name in parsed:
                raise self.fail(where + "name", f"body {name!r} defined twice")
            mass = self.number(b, "mass", where)
            if mass < 0:
                raise self.fail(where + "mass", f"must be >= 0, got {mass}")
            com = np.array(self.vector(b, "com", where, (0.0, 0.0, 0.0)))
            inertia = self.inertia(b, where)
            parsed[name] = (mass, com, inertia)
        for i, pm in enumerate(self.tables(raw, "point_masses", required=False)):
            where = f"point_masses[{i}]."
            self.check_unknown(pm, {"body", "mass", "position"}, where)
            body = self.string(pm, "body", where)
            if body not in parsed:
                raise self.fail(where + "body", f"unknown body {body!r}")
            m = self.number(pm, "mass", where)
            if m <= 0:
                raise self.fail(where + "mass", f"must be > 0, got {m}")
            r = np.array(self.vector(pm, "position", where))
            with np.errstate(over="ignore", invalid="ignore"):
                merged = _merge_point_mass(*parsed[body], m, r)
            if not all(np.all(np.isfinite(v)) for v in merged):
                raise self.fail(where + "mass", "merging it into its body overflows")
            parsed[body] = merged
        if sum(v[0] for v in parsed.values()) <= 0:
            raise self.fail("bodies", "total mass must be > 0")
        return tuple(Body(n, m, _vec(c), _mat(inertia)) for n, (m, c, inertia) in parsed.items())

    def inertia(self, b: dict[str, Any], where: str) -> np.ndarray:
        """A body's inertia tensor about its COM, checked physically possible."""
        value = b.get("inertia", [0.0] * 6)
        if (
            not isinstance(value, list)
            or len(value) != 6
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise self.fail(
                where + "inertia", "must be [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (6 numbers, kg m^2)"
            )
        numbers = [_finite(v) for v in value]
        if None in numbers:
            raise self.fail(where + "inertia", "must be finite")
        ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in value)
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        with np.errstate(over="ignore", invalid="ignore"):
            eig = np.linalg.eigvalsh(tensor)
        if not np.all(np.isfinite(eig)):
            raise self.fail(where + "inertia", "is too large (its principal moments overflow)")
        scale = max(1.0, float(np.max(np.abs(eig))))
        if eig[0] < -1e-12 * scale:
            raise self.fail(where + "inertia", f"is not positive semidefinite (eigenvalues {eig})")
        e = np.sort(eig)
        if e[0] + e[1] < e[2] - 1e-9 * scale:
            raise self.fail(
                where + "inertia", f"violates the triangle inequality (principal moments {e})"
            )
        return tensor

    def base_rotations(self, base: dict[str, Any], dimension: int) -> tuple[BaseRotation, ...]:
        """The base angles: one about x when planar, three Euler angles when spatial."""
        value = base.get("coordinates")
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail("base.coordinates", "must be a list of {name, axis} tables")
        rotations = []
        for i, r in enumerate(value):
            where = f"base.coordinates[{i}]."
            self.check_unknown(r, {"name", "axis"}, where)
            name = self.string(r, "name", where)
            axis = self.string(r, "axis", where)
            if axis not in _AXES:
                raise self.fail(where + "axis", f"must be 'x', 'y' or 'z', got {axis!r}")
            rotations.append(BaseRotation(name, axis))
        axes = [r.axis for r in rotations]
        if dimension == 2 and axes != ["x"]:
            raise self.fail(
                "base.coordinates", f"a planar model has one angle about 'x', got {axes}"
            )
        if dimension == 3 and (len(axes) != 3 or axes[0] == axes[1] or axes[1] == axes[2]):
            raise self.fail(
                "base.coordinates",
                f"a spatial model needs three Euler angles (e.g. z, y, x), got {axes}",
            )
        return tuple(rotations)

    def joints(
        self, raw: dict[str, Any], body_names: list[str], base_body: str, dimension: int
    ) -> tuple[Joint, ...]:
        """The ``[[joints]]``, checked to form one tree below the base body."""
        joints = []
        children: dict[str, int] = {}
        for i, j in enumerate(self.tables(raw, "joints")):
            where = f"joints[{i}]."
            self.check_unknown(
                j, {"name", "type", "parent", "child", "origin", "rpy", "axis"}, where
            )
            kind = j.get("type", "revolute")
            if kind != "revolute":
                raise self.fail(
                    where + "type", f"only 'revolute' joints are supported, got {kind!r}"
                )
            name = self.string(j, "name", where)
            if not name.isidentifier():
                raise self.fail(where + "name", f"must be an identifier, got {name!r}")
            parent = self.string(j, "parent", where)
            child = self.string(j, "child", where)
            for key, body in (("parent", parent), ("child", child)):
                if body not in body_names:
                    raise self.fail(where + key, f"unknown body {body!r}")
            if child == base_body:
                raise self.fail(
                    where + "child", f"the base body {base_body!r} cannot have a parent"
                )
            if child in children:
                raise self.fail(
                    where + "child",
                    f"body {child!r} already has parent joint joints[{children[child]}]",
                )
            children[child] = i
            origin = self.vector(j, "origin", where, (0.0, 0.0, 0.0))
            rpy = self.vector(j, "rpy", where, (0.0, 0.0, 0.0))
            axis = np.array(self.vector(j, "axis", where))
            norm = float(np.linalg.norm(axis))
            if norm < 1e-12:
                raise self.fail(where + "axis", "must be nonzero")
            axis = axis / norm
            if dimension == 2 and (any(rpy) or abs(abs(axis[0]) - 1.0) > 1e-12):
                raise self.fail(where + "axis", "a planar model's joints turn about x with rpy = 0")
            joints.append(Joint(name, parent, child, origin, rpy, _vec(axis)))
        # Every body must hang from the base through a chain of joints (a tree, no cycles).
        parent_of = {j.child: j.parent for j in joints}
        for b in body_names:
            seen = {b}
            node = b
            while node != base_body:
                if node not in parent_of:
                    raise self.fail(
                        "joints", f"body {b!r} is not connected to the base {base_body!r}"
                    )
                node = parent_of[node]
                if node in seen:
                    raise self.fail("joints", f"the joints form a cycle through body {node!r}")
                seen.add(node)
        return tuple(joints)

    def points(self, raw: dict[str, Any], body_names: list[str]) -> tuple[Point, ...]:
        """The named ``[[points]]``."""
        points = []
        for i, p in enumerate(self.tables(raw, "points")):
            where = f"points[{i}]."
            self.check_unknown(p, {"name", "body", "position"}, where)
            name = self.string(p, "name", where)
            if not name.isidentifier():
                raise self.fail(where + "name", f"must be an identifier, got {name!r}")
            body = self.string(p, "body", where)
            if body not in body_names:
                raise self.fail(where + "body", f"unknown body {body!r}")
            points.append(Point(name, body, self.vector(p, "position", where)))
        return tuple(points)

    def linear_map(
        self, table: dict[str, Any], coordinates: tuple[str, ...], field: str
    ) -> tuple[tuple[float, ...], ...]:
        """Parse ``{new: "expression of old"}``; missing coordinates map to themselves."""
        symbols = {c: sympy.Symbol(c) for c in coordinates}
        rows = []
        for i, c in enumerate(coordinates):
            text = table.get(c, c)
            if not isinstance(text, str):
                raise self.fail(f"{field}.{c}", f"must be a string expression, got {text!r}")
            try:
                expr = sympy.sympify(text, locals=symbols)
            except (sympy.SympifyError, SyntaxError, TypeError):
                raise self.fail(f"{field}.{c}", f"cannot parse {text!r}") from None
            unknown = expr.free_symbols - set(symbols.values())
            if unknown:
                raise self.fail(
                    f"{field}.{c}", f"unknown coordinate(s) {sorted(map(str, unknown))}"
                )
            poly = sympy.Poly(expr, *symbols.values()) if expr.free_symbols else None
            if poly is None or poly.total_degree() != 1 or not poly.coeff_monomial(1).is_zero:
                raise self.fail(f"{field}.{c}", f"must be linear in the coordinates, got {text!r}")
            rows.append(tuple(float(expr.coeff(symbols[d])) for d in coordinates))
            del i
        for key in table:
            if key not in symbols:
                raise self.fail(f"{field}.{key}", "unknown coordinate")
        if abs(np.linalg.det(np.array(rows))) < 1e-12:
            raise self.fail(field, "the coordinate map is singular")
        return tuple(rows)

    def domains(
        self,
        raw: dict[str, Any],
        coordinates: tuple[str, ...],
        point_names: set[str],
        base_rotations: tuple[BaseRotation, ...],
    ) -> tuple[Domain, ...]:
        """The ``[[domains]]``, checked to form one cycle through ``next``."""
        domains = []
        for i, d in enumerate(self.tables(raw, "domains")):
            where = f"domains[{i}]."
            self.check_unknown(
                d, {"name", "stance", "swing", "hip", "next", "relabel", "phase_frame"}, where
            )
            name = self.string(d, "name", where)
            if not name.isidentifier():
                raise self.fail(where + "name", f"must be an identifier, got {name!r}")
            fields = {}
            for key in ("stance", "swing", "hip"):
                fields[key] = self.string(d, key, where)
                if fields[key] not in point_names:
                    raise self.fail(where + key, f"unknown point {fields[key]!r}")
            if fields["stance"] == fields["swing"]:
                raise self.fail(where + "swing", "must differ from the stance point")
            relabel_raw = d.get("relabel", {})
            if not isinstance(relabel_raw, dict):
                raise self.fail(where + "relabel", "must be a table {coordinate = expression}")
            relabel = self.linear_map(relabel_raw, coordinates, where + "relabel")
            frame = self.string(d, "phase_frame", where) if "phase_frame" in d else "world"
            if frame not in PHASE_FRAMES:
                allowed = ", ".join(PHASE_FRAMES)
                raise self.fail(where + "phase_frame", f"must be one of {allowed}, got {frame!r}")
            if frame == "heading" and not any(r.axis == "z" for r in base_rotations):
                raise self.fail(
                    where + "phase_frame", '"heading" needs a base yaw angle (axis "z")'
                )
            domains.append(
                Domain(
                    name,
                    fields["stance"],
                    fields["swing"],
                    fields["hip"],
                    self.string(d, "next", where),
                    relabel,
                    frame,
                )
            )
        names = [d.name for d in domains]
        if not names:
            raise self.fail("domains", "needs at least one [[domains]] entry")
        if len(set(names)) != len(names):
            raise self.fail("domains", "two domains share a name")
        for i, d in enumerate(domains):
            if d.next not in names:
                raise self.fail(f"domains[{i}].next", f"unknown domain {d.next!r}")
        # The domains must form one directed cycle v -> mu(v) visiting each once (paper, sec. 2).
        order = [names[0]]
        while True:
            nxt = next(d.next for d in domains if d.name == order[-1])
            if nxt == names[0]:
                break
            if nxt in order:
                raise self.fail("domains", f"next links do not form one cycle (repeat at {nxt!r})")
            order.append(nxt)
        if len(order) != len(domains):
            raise self.fail(
                "domains", f"domains {sorted(set(names) - set(order))} are not on the cycle"
            )
        return tuple(domains)


#: Probe configurations of the mass-matrix check: q_k = sin(probe (k + 1) + 0.4), rad.
_PROBES = (0.7548776662, 1.3247179572)
#: M counts as singular when its smallest eigenvalue is below this fraction of its largest
#: (a joint that moves nothing gives an exact zero up to round-off, ~1e-16).
_SINGULAR_RTOL = 1e-12


class _Kinematics:
    """Numeric forward kinematics of a spec at ``q``, world axes, base origin at 0."""

    def __init__(self, spec: RobotSpec, q: np.ndarray) -> None:
        self.spec = spec
        n = spec.n_q
        index = {c: i for i, c in enumerate(spec.coordinates)}
        self.axes = np.zeros((n, 3))
        self.origins = np.zeros((n, 3))
        self.body_of: dict[int, str] = {}
        R = np.eye(3)
        base_chain = []
        for r in spec.base_rotations:
            k = index[r.name]
            self.axes[k] = R @ np.array(_AXES[r.axis])
            self.body_of[k] = spec.base_body
            base_chain.append(k)
            R = R @ _rotation(_AXES[r.axis], q[k])
        self.frames: dict[str, tuple[np.ndarray, np.ndarray]] = {spec.base_body: (R, np.zeros(3))}
        self.chain: dict[str, list[int]] = {spec.base_body: base_chain}
        pending = list(spec.joints)
        while pending:  # joints in an order where each parent is known (a validated tree)
            j = next(j for j in pending if j.parent in self.frames)
            pending.remove(j)
            Rp, op = self.frames[j.parent]
            Rj = Rp @ rpy_matrix(j.rpy)
            k = index[j.name]
            self.axes[k] = Rj @ np.array(j.axis)
            self.origins[k] = op + Rp @ np.array(j.origin)
            self.body_of[k] = j.child
            self.frames[j.child] = (Rj @ _rotation(j.axis, q[k]), self.origins[k])
            self.chain[j.child] = self.chain[j.parent] + [k]

    def jacobian(self, body: str, local: Vec3) -> np.ndarray:
        """Jacobian of the world position of a body point w.r.t. q, ``(3, n_q)``."""
        R, o = self.frames[body]
        p = o + R @ np.array(local)
        J = np.zeros((3, self.spec.n_q))
        for k in self.chain[body]:
            J[:, k] = np.cross(self.axes[k], p - self.origins[k])
        return J

    def pinned_mass_matrix(self, stance: str) -> np.ndarray:
        """``M = sum m Jv^T Jv + Jw^T I Jw`` with velocities relative to the stance point."""
        point = self.spec.point(stance)
        Js = self.jacobian(point.body, point.position)
        M = np.zeros((self.spec.n_q, self.spec.n_q))
        for b in self.spec.bodies:
            R, _ = self.frames[b.name]
            Jv = self.jacobian(b.name, b.com) - Js
            Jw = np.zeros((3, self.spec.n_q))
            for k in self.chain[b.name]:
                Jw[:, k] = self.axes[k]
            I_world = R @ np.array(b.inertia) @ R.T
            M += b.mass * Jv.T @ Jv + Jw.T @ I_world @ Jw
        return M


def _rotation(axis: Vec3, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about the unit vector ``axis`` (Rodrigues)."""
    a = np.array(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _merge_point_mass(
    mass: float, com: np.ndarray, inertia: np.ndarray, m: float, r: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Add a point mass ``m`` at ``r`` to a body; the inertia moves to the new COM."""
    total = mass + m
    new_com = (mass * com + m * r) / total

    def shift(mass_: float, d: np.ndarray) -> np.ndarray:
        return mass_ * (float(d @ d) * np.eye(3) - np.outer(d, d))

    new_inertia = inertia + shift(mass, com - new_com) + shift(m, r - new_com)
    return total, new_com, new_inertia


def _finite(value: int | float) -> float | None:
    """``float(value)`` if it is finite (an int too large for a float is not)."""
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _short(value: Any) -> str:
    """``repr`` of a value, cut to 40 characters (a 400-digit integer stays readable)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _vec(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _mat(m: np.ndarray) -> Mat3:
    return (_vec(m[0]), _vec(m[1]), _vec(m[2]))


def axis_vector(axis: str) -> Vec3:
    """Unit vector of the world axis ``'x'``, ``'y'`` or ``'z'``."""
    return _AXES[axis]


def rpy_matrix(rpy: tuple[float, ...]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) Ry(pitch) Rx(roll)`` (rad)."""
    r, p, y = rpy
    cr, sr = math.cos(r), math.sin(r)
    cp, sp = math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
