r"""Any walk as an interactive 3D animation: one self-contained HTML file (meshcat viewer).

The robot is drawn from its spec's geometry: each body is a set of capsules from its
frame origin to its child joints and to its named points (the base body also to twice
its centre of mass, the top of a torso), point feet are spheres, each leg in its own
colour. The bodies move by their frames (:func:`synth.experiments.figures.body_frames`,
the stick figures' kinematics: the stance foot fixes its body's origin and the others
follow the kinematic tree with the model's body rotations), so a planar model moves in
its y-z plane with the same code. The ground (tilted by the
model's slope, so that gravity points down on screen), the centre-of-mass path, a push
as an arrow at its point during its window, and optionally the stance-foot contact with
its friction cone complete the scene. A fall ends on the state the simulator stopped in
(the failing step itself is not recorded: the last impact moves linearly to it), named
in the caption.

The motion is sampled at a display rate ``fps`` of simulated time (frame ``k`` at
``t_k = t_0 + k / fps``, plus the walk's last instant), not at the integrator's: at
30 frames/s a 100-step walk is a few thousand frames. The viewer plays it at real time
(clip time = simulated time) with meshcat's play, pause and time controls, the camera
following the centre of mass; the user can orbit and zoom around it.

The HTML is the ``templates/animation/walk.html.jinja`` page: meshcat's viewer bundle
(``main.min.js`` from the ``meshcat`` package) and the scene as meshcat's own commands
(``set_object``, ``set_transform``, ``set_property``, ``set_animation``), msgpack
encoded and embedded in base64, as meshcat's static export does, with no server. The
animation's key frames are three.js's flat ``times``/``values`` arrays of float32 (the
form three.js's ``AnimationClip.parse`` reads) instead of meshcat's per-key maps, which
are about four times larger. Units: m, s, rad, N.
"""

from __future__ import annotations

import base64
import functools
import html
import math
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import umsgpack
from meshcat.commands import SetObject, SetProperty, SetTransform
from meshcat.path import Path as ScenePath
from scipy.spatial.transform import Rotation

from modelgen.emit import render_template
from modelgen.files import write_text_atomic
from modelgen.runtime import GeneratedModel
from modelgen.spec import RobotSpec
from synth.errors import InvalidInput
from synth.experiments.figures import body_frames
from synth.experiments.walks import Failure, Push, WalkResult
from synth.sim.records import StepRecord

__all__ = [
    "DISPLAY_FPS",
    "TEMPLATE",
    "WalkAnimation",
    "animatable",
    "animate_steps",
    "animate_walk",
    "write_html",
]

Array = np.ndarray

#: Frames per second of simulated time: smooth at real time, small files.
DISPLAY_FPS = 30.0
#: The page template, under ``templates/``.
TEMPLATE = "animation/walk.html.jinja"
#: Leg colours, by the index of the contact point that ends the leg; the rest (torso).
LEG_COLOURS = (0xD62728, 0x1F77B4, 0x2CA02C, 0x9467BD)
TORSO_COLOUR = 0x4D4D4D
GROUND_COLOUR, GRID_COLOUR = 0xE4E1D8, 0xA8A398
COM_COLOUR, PUSH_COLOUR, CONE_COLOUR = 0x222222, 0xFF7F0E, 0xE6B800
#: Sizes as fractions of the robot's height (its highest point in the first frame).
LINK_RADIUS, TORSO_RADIUS, FOOT_RADIUS, COM_RADIUS = 0.028, 0.06, 0.042, 0.032
#: Distance between a planar model's drawn legs (robot heights), which share one plane.
PLANAR_LEG_GAP = 0.09
#: Ground grid spacing (m) and the margin of the ground around the walk (robot heights).
GRID_SPACING, GROUND_MARGIN = 0.25, 1.0
#: The camera's offset from the centre of mass (world x, y, z; robot heights): from the
#: robot's +x side, behind and above it: a planar robot from its side, a sideways push in depth.
CAMERA_OFFSET = (1.4, -1.6, 0.5)
#: Height of the followed point above the ground under the centre of mass (robot heights).
FOLLOW_HEIGHT = 0.5
#: three.js's discrete interpolation (``THREE.InterpolateDiscrete``).
_DISCRETE = 2300
_ROOT = ("meshcat", "walk")


# ---------------------------------------------------------------------- the drawn bodies
@dataclass(frozen=True)
class _Part:
    """One solid of a body, in its frame: a capsule ``a -> b`` or a sphere at ``a``."""

    a: Array
    b: Array | None
    radius: float
    colour: int


def _leg_of(spec: RobotSpec) -> dict[str, int]:
    """Index of the contact whose leg each body belongs to (absent: the torso)."""
    parent = {j.child: j.parent for j in spec.joints}
    legs: dict[str, int] = {}
    for i, contact in enumerate(spec.contacts()):
        body = spec.point(contact).body
        chain = [body]
        while chain[-1] in parent and parent[chain[-1]] != spec.base_body:
            chain.append(parent[chain[-1]])
        for b in chain:
            legs.setdefault(b, i)
    return legs


def _parts(spec: RobotSpec, size: float, planar: bool = False) -> dict[str, list[_Part]]:
    """The solids of every body (body frame, m): links, torso, point feet.

    A planar model's legs share one plane and would be drawn through each other: they are
    drawn side by side instead, leg ``i`` of ``L`` moved by ``(i - (L - 1) / 2)
    PLANAR_LEG_GAP`` robot heights along x (the axis of every rotation, so the offset stays
    a world-x offset; the poses are not changed).
    """
    legs = _leg_of(spec)
    count = len(set(legs.values()))
    contacts = set(spec.contacts())
    base_has_foot = any(spec.point(c).body == spec.base_body for c in contacts)
    out: dict[str, list[_Part]] = {b.name: [] for b in spec.bodies}
    ends: dict[str, list[Array]] = {b.name: [] for b in spec.bodies}
    for j in spec.joints:
        ends[j.parent].append(np.asarray(j.origin, dtype=float))
    for p in spec.points:
        ends[p.body].append(np.asarray(p.position, dtype=float))
    base = spec.body(spec.base_body)
    torso_top = 2.0 * np.asarray(base.com, dtype=float)
    for body, targets in ends.items():
        colour = LEG_COLOURS[legs[body] % len(LEG_COLOURS)] if body in legs else TORSO_COLOUR
        thick = body == spec.base_body and not base_has_foot
        radius = (TORSO_RADIUS if thick else LINK_RADIUS) * size
        if body == spec.base_body:
            targets = targets + [torso_top]
        for end in targets:
            if np.linalg.norm(end) > 1e-9:
                out[body].append(_Part(np.zeros(3), end, radius, colour))
    for c in spec.contacts():
        p = spec.point(c)
        colour = LEG_COLOURS[legs.get(p.body, 0) % len(LEG_COLOURS)]
        out[p.body].append(_Part(np.asarray(p.position, float), None, FOOT_RADIUS * size, colour))
    if planar and count > 1:
        for body, leg in legs.items():
            shift = np.array([(leg - (count - 1) / 2) * PLANAR_LEG_GAP * size, 0.0, 0.0])
            out[body] = [
                _Part(q.a + shift, None if q.b is None else q.b + shift, q.radius, q.colour)
                for q in out[body]
            ]
    return {b: parts for b, parts in out.items() if parts}


# ---------------------------------------------------------------------- sampled motion
@dataclass(frozen=True, eq=False)
class _Motion:
    """A walk at the display frames: times, step and plant state of each frame."""

    t: Array  # (K,) s
    step: Array  # (K,) step index
    x: Array  # (K, n_x)
    domains: tuple[str, ...]  # (n,) domain of each step
    x_minus: Array  # (n, n_x) pre-impact state of each step


def _frame_times(t0: float, t1: float, fps: float) -> Array:
    """``t0 + k / fps`` up to ``t1``, and ``t1`` itself (s)."""
    n = int(math.floor((t1 - t0) * fps * (1 + 1e-12)))
    t = t0 + np.arange(n + 1) / fps
    return t if t1 - t[-1] <= 1e-9 else np.append(t, t1)


def _step_of(t: Array, starts: Array) -> Array:
    """Index of the step whose interval ``[start_i, start_{i+1}]`` holds each time."""
    return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, starts.size - 1)


def _with_fall(motion: _Motion, failure: Failure | None, n_x: int) -> _Motion:
    """``motion`` and, if the fall's state is known, one last frame at the fall.

    The failing step is not recorded (the simulator stops inside it), so the viewer
    moves linearly from the last impact to the state at the fall. A fall at the last
    impact itself (e.g. an impulse the ground cannot give) replaces that frame: the same
    pose, in the failing step's coordinates.
    """
    if failure is None or failure.x is None:
        return motion
    keep = motion.t.size - (1 if failure.t <= motion.t[-1] + 1e-12 else 0)
    return _Motion(
        t=np.append(motion.t[:keep], max(failure.t, motion.t[-1])),
        step=np.append(motion.step[:keep], len(motion.x_minus)),
        x=np.vstack([motion.x[:keep], np.asarray(failure.x, dtype=float)[:n_x]]),
        domains=(*motion.domains[: len(motion.x_minus)], failure.domain),
        x_minus=motion.x_minus,
    )


def animatable(result: WalkResult) -> bool:
    """Whether the walk has anything to show: a recorded step, or the state of its fall."""
    recorded = result.trace is not None and bool(result.trace.domain)
    return recorded or (result.failure is not None and result.failure.x is not None)


def _motion_of_result(model: GeneratedModel, result: WalkResult, fps: float) -> _Motion:
    """The walk's trace (every ``sample_dt``, each impact) at the frames, then its fall."""
    trace = result.trace
    if not animatable(result):
        raise InvalidInput(f"{model.name}: walk {result.name!r} has no recorded step to animate")
    if trace is None or not trace.domain:  # fell in its first step: the start, the fall
        assert result.failure is not None
        start = _Motion(
            np.array([result.t_starts[0]]), np.array([0]), result.x_starts[:1, : model.n_x],
            (result.failure.domain,), np.empty((0, model.n_x)),
        )  # fmt: skip
        return _with_fall(start, result.failure, model.n_x)
    n = len(trace.domain)
    starts = np.array([trace.t[trace.step == i][0] for i in range(n)])
    t = _frame_times(float(trace.t[0]), float(trace.t[-1]), fps)
    step = _step_of(t, starts)
    x = np.empty((t.size, model.n_x))
    x_minus = np.empty((n, model.n_x))
    for i in range(n):
        rows = trace.step == i
        ts, xs = trace.t[rows], trace.x[rows]
        x_minus[i] = xs[-1]
        sel = step == i
        for c in range(model.n_x):  # linear within the step: the state jumps at impacts
            x[sel, c] = np.interp(t[sel], ts, xs[:, c])
    return _with_fall(_Motion(t, step, x, tuple(trace.domain), x_minus), result.failure, model.n_x)


def _motion_of_steps(
    model: GeneratedModel, steps: Sequence[StepRecord], fps: float, failure: Failure | None
) -> _Motion:
    """The steps' dense trajectories (the plant's ``n_x`` states) at the frames, the fall."""
    if not steps:
        raise InvalidInput(f"{model.name}: no step to animate")
    starts = np.array([r.t_start for r in steps])
    t = _frame_times(steps[0].t_start, steps[-1].t_impact, fps)
    step = _step_of(t, starts)
    x = np.empty((t.size, model.n_x))
    for i, rec in enumerate(steps):
        sel = step == i
        if sel.any():
            ts = np.clip(t[sel], rec.t_start, rec.t_impact)
            x[sel] = rec.trajectory(ts)[: model.n_x].T
    x_minus = np.array([r.x_minus[: model.n_x] for r in steps])
    return _with_fall(_Motion(t, step, x, tuple(r.domain for r in steps), x_minus), failure,
                      model.n_x)  # fmt: skip


# ---------------------------------------------------------------------- the animation
@dataclass(frozen=True, eq=False)
class WalkAnimation:
    """A walk ready to draw: body poses, overlays and caption at the display frames.

    Attributes:
        model: Model name.
        caption: Lines shown over the scene (plain text): what walked, the push.
        fps: Display frames per second of simulated time.
        t: Frame times, s ``(K,)``.
        bodies: The drawn bodies ``(B,)``.
        positions: Their frame origins, m ``(K, B, 3)`` (model world frame).
        quaternions: Their orientations ``(x, y, z, w)`` ``(K, B, 4)``.
        com: Centre of mass, m ``(K, 3)``.
        stance: Stance-foot position, m ``(K, 3)``.
        slope: Ground slope, rad (the model's world is the ground's frame).
        size: Robot height in the first frame, m (the scale of the drawing).
        parts: The solids of each drawn body (its frame).
        push: ``(force (3,) N, window (t_on, t_off) s, point positions (K, 3) m)`` or None.
        friction: Friction coefficient of the drawn stance-foot cone; ``None``: no cone.
        contact: Draw the stance-foot marker.
        failure: The fall, if the walk fell.
    """

    model: str
    caption: tuple[str, ...]
    fps: float
    t: Array
    bodies: tuple[str, ...]
    positions: Array
    quaternions: Array
    com: Array
    stance: Array
    slope: float
    size: float
    parts: dict[str, list[_Part]]
    push: tuple[Array, tuple[float, float], Array] | None = None
    friction: float | None = None
    contact: bool = False
    failure: Failure | None = None

    @property
    def frames(self) -> int:
        """Number of frames ``K``."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """Simulated time from the first to the last frame, s."""
        return float(self.t[-1] - self.t[0])

    def commands(self) -> list[dict[str, Any]]:
        """The scene as meshcat commands (plain dicts, in the order the viewer applies)."""
        return _commands(self)

    def html(self) -> str:
        """The self-contained page (viewer, scene and animation embedded)."""
        packed = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in self.commands()]
        fall = []
        if self.failure is not None:
            f = self.failure
            shown = f" (shown to the last impact, t = {self.t[-1]:.3f} s)"
            fall = [
                f"fell in step {f.step}: {f.error} at t = {f.t:.3f} s"
                + (shown if f.t - self.t[-1] > 1e-6 else ""),
                f.message,
            ]
        return render_template(
            TEMPLATE,
            title=html.escape(f"{self.model}: {self.caption[0]}"),
            caption=[html.escape(line) for line in self.caption],
            fall=[html.escape(line) for line in fall],
            viewer=_viewer_script(),
            commands=packed,
        )

    def _repr_html_(self) -> str:
        """Jupyter: the page in an iframe."""
        page = html.escape(self.html(), quote=True)
        return f'<iframe srcdoc="{page}" style="width: 100%; height: 520px; border: none"></iframe>'


def animate_walk(
    model: GeneratedModel,
    spec: RobotSpec,
    result: WalkResult,
    *,
    fps: float = DISPLAY_FPS,
    friction: float | None = None,
    contact: bool = False,
) -> WalkAnimation:
    """The animation of a walk (:func:`synth.experiments.walks.walk`), from its trace.

    Args:
        model: The generated model that walked.
        spec: Its description (the geometry of its bodies).
        result: The walk; its push is drawn during its window, its fall named.
        fps: Display frames per second of simulated time.
        friction: Draw the stance foot's friction cone of this coefficient.
        contact: Draw a marker at the stance foot.
    """
    motion = _motion_of_result(model, result, _check_fps(model, fps))
    lines = [f"{result.name}: {result.steps} of {result.steps_requested} steps"]
    return _animation(
        model, spec, motion, lines, result.push, result.push_window, result.failure,
        fps=fps, friction=friction, contact=contact,
    )  # fmt: skip


def animate_steps(
    model: GeneratedModel,
    spec: RobotSpec,
    steps: Sequence[StepRecord],
    *,
    name: str = "walk",
    fps: float = DISPLAY_FPS,
    friction: float | None = None,
    contact: bool = False,
    push: Push | None = None,
    window: tuple[float, float] | None = None,
    failure: Failure | None = None,
) -> WalkAnimation:
    """The animation of simulated steps (:func:`synth.sim.hybrid.simulate`'s ``steps``).

    The plant's states are the first ``n_x`` of each record's trajectory (an observer
    loop's estimates follow them). Arguments as :func:`animate_walk`; ``name`` titles it,
    ``push`` is drawn during its actual ``window`` (s), and ``failure`` (the step after
    the last record) is named.
    """
    motion = _motion_of_steps(model, steps, _check_fps(model, fps), failure)
    lines = [f"{name}: {len(steps)} steps"]
    return _animation(
        model, spec, motion, lines, push, window, failure,
        fps=fps, friction=friction, contact=contact,
    )  # fmt: skip


def write_html(animation: WalkAnimation, path: str | Path) -> Path:
    """Write the animation's page to ``path`` (atomically); returns the path."""
    return write_text_atomic(Path(path), animation.html())


def _check_fps(model: GeneratedModel, fps: float) -> float:
    if not (math.isfinite(fps) and fps > 0):
        raise InvalidInput(f"{model.name}: animation fps must be > 0, got {fps}")
    return fps


def _animation(
    model: GeneratedModel,
    spec: RobotSpec,
    motion: _Motion,
    lines: list[str],
    push: Push | None,
    window: tuple[float, float] | None,
    failure: Failure | None,
    *,
    fps: float,
    friction: float | None,
    contact: bool,
) -> WalkAnimation:
    n_q = model.n_q
    # each impact moves the stance foot to where the swing foot landed
    feet = [np.zeros(3)]
    for domain, xm in zip(motion.domains, motion.x_minus, strict=False):  # (the fall's: none)
        d = spec.domain(domain)
        pts = model.points(domain, xm[:n_q])
        feet.append(feet[-1] + pts[d.swing] - pts[d.stance])
    frames = [
        body_frames(model, spec, motion.domains[k], motion.x[i, :n_q], feet[k])
        for i, k in enumerate(motion.step)
    ]
    first = frames[0]
    heights = [o[2] for o, _ in first.values()]
    heights += [
        (first[p.body][0] + first[p.body][1] @ np.asarray(p.position))[2] for p in spec.points
    ]
    size = float(max(heights))
    size = size if size > 1e-3 else 1.0
    parts = _parts(spec, size, planar=int(model.meta.get("dimension", 3)) == 2)
    bodies = tuple(b for b in model.bodies if b in parts)
    positions = np.array([[f[b][0] for b in bodies] for f in frames])
    rotations = np.array([[f[b][1] for b in bodies] for f in frames])
    quaternions = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_quat()
    com = np.array(
        [feet[k] + model.com(motion.domains[k], motion.x[i])[0] for i, k in enumerate(motion.step)]
    )
    stance = np.array(feet)[motion.step]
    drawn_push = None
    if push is not None and window is not None:
        if push.point == "com":
            where = com
        else:
            p = spec.point(push.point)
            where = np.array([f[p.body][0] + f[p.body][1] @ np.asarray(p.position) for f in frames])
        drawn_push = (np.asarray(push.force, float), window, where)
        lines.append(
            f"push {np.linalg.norm(push.force):.4g} N at {push.point} in step {push.step}, "
            f"t = {window[0]:.3f} to {window[1]:.3f} s"
        )
    return WalkAnimation(
        model=model.name,
        caption=tuple(lines),
        fps=fps,
        t=motion.t,
        bodies=bodies,
        positions=positions,
        quaternions=quaternions.reshape(len(frames), len(bodies), 4),
        com=com,
        stance=stance,
        slope=float(model.meta.get("slope", 0.0)),
        size=size,
        parts=parts,
        push=drawn_push,
        friction=friction,
        contact=contact,
        failure=failure,
    )


# ---------------------------------------------------------------------- meshcat commands
@functools.cache
def _viewer_script() -> str:
    """The viewer bundle of the meshcat package (three.js, the viewer, its controls)."""
    return (Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js").read_text()


def _path(*names: str) -> ScenePath:
    return ScenePath(_ROOT + names)


def _f32(a: Any) -> umsgpack.Ext:
    """A float32 array as msgpack's typed-array extension (``Float32Array`` in the viewer)."""
    return umsgpack.Ext(0x17, np.ascontiguousarray(a, dtype="<f4").tobytes())


def _track(name: str, kind: str, times: Array, values: Array, discrete: bool = False) -> Any:
    out = {"name": name, "type": kind, "times": _f32(times), "values": _f32(values)}
    if discrete:
        out["interpolation"] = _DISCRETE
    return out


def _segment_matrix(a: Array, b: Array) -> Array:
    """Pose of meshcat's cylinder (its axis along y, centred) from ``a`` to ``b``."""
    axis = (b - a) / np.linalg.norm(b - a)
    y = np.array([0.0, 1.0, 0.0])
    rot, _ = Rotation.align_vectors([axis], [y])
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = (a + b) / 2.0
    return T


def _solid(
    path: ScenePath, geometry: Any, colour: int, T: Array | None = None, opacity: float = 1.0
) -> list[dict[str, Any]]:
    material = mg.MeshPhongMaterial(color=colour, opacity=opacity)
    out = [SetObject(geometry, material, path).lower()]
    if T is not None:
        out.append(SetTransform(T, path).lower())
    return out


def _translation(p: Any) -> Array:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _commands(anim: WalkAnimation) -> list[dict[str, Any]]:
    cmds: list[dict[str, Any]] = [
        SetProperty("visible", False, ScenePath(("Grid",))).lower(),
        SetProperty("visible", False, ScenePath(("Axes",))).lower(),
        SetProperty("top_color", [1.0, 1.0, 1.0], ScenePath(("Background",))).lower(),
        SetProperty("bottom_color", [0.80, 0.84, 0.90], ScenePath(("Background",))).lower(),
    ]
    # the model's world is the ground's frame: turn it so that gravity points down
    tilt = np.eye(4)
    tilt[:3, :3] = Rotation.from_rotvec([-anim.slope, 0.0, 0.0]).as_matrix()
    cmds.append(SetTransform(tilt, ScenePath(_ROOT)).lower())
    cmds += _ground(anim)
    for body in anim.bodies:
        for i, part in enumerate(anim.parts[body]):
            path = _path("robot", body, f"part{i}")
            if part.b is None:
                cmds += _solid(path, mg.Sphere(part.radius), part.colour, _translation(part.a))
                continue
            length = float(np.linalg.norm(part.b - part.a))
            cyl = mg.Cylinder(length, part.radius)
            cmds += _solid(path, cyl, part.colour, _segment_matrix(part.a, part.b))
            for j, end in enumerate((part.a, part.b)):
                cap = _path("robot", body, f"part{i}_end{j}")
                cmds += _solid(cap, mg.Sphere(part.radius), part.colour, _translation(end))
    line = mg.Line(mg.PointsGeometry(anim.com.T), mg.LineBasicMaterial(color=COM_COLOUR))
    cmds.append(SetObject(line, path=_path("com_path")).lower())
    cmds += _solid(_path("com"), mg.Sphere(COM_RADIUS * anim.size), COM_COLOUR)
    frames = (anim.t - anim.t[0]) * anim.fps  # key times in frames, meshcat's convention
    clips = []
    for b, body in enumerate(anim.bodies):
        clips.append(
            (
                _path("robot", body),
                [
                    _track(".position", "vector3", frames, anim.positions[:, b]),
                    _track(".quaternion", "quaternion", frames, anim.quaternions[:, b]),
                ],
            )
        )
    clips.append((_path("com"), [_track(".position", "vector3", frames, anim.com)]))
    if anim.contact or anim.friction is not None:
        cmds += _stance_overlay(anim)
        clips.append((_path("stance"), [_track(".position", "vector3", frames, anim.stance, True)]))
    if anim.push is not None:
        cmds += _push_arrow(anim)
        force, (t_on, t_off), where = anim.push
        key = np.array([0.0, t_on - anim.t[0], t_off - anim.t[0]]) * anim.fps
        visible = {
            "name": ".visible",
            "type": "boolean",
            "times": _f32(key),
            "values": [False, True, False],
            "interpolation": _DISCRETE,
        }
        clips.append((_path("push"), [_track(".position", "vector3", frames, where), visible]))
    # the camera orbits the viewer's origin: keep the point under the centre of mass there
    follow = anim.com.copy()
    follow[:, 2] = FOLLOW_HEIGHT * anim.size
    follow = follow @ tilt[:3, :3].T
    clips.append((ScenePath(_ROOT), [_track(".position", "vector3", frames, -follow)]))
    offset = np.asarray(CAMERA_OFFSET) * anim.size  # world (x, y, z) -> the camera's (x, z, -y)
    camera = ScenePath(("Cameras", "default", "rotated", "<object>"))
    cmds.append(SetProperty("position", [offset[0], offset[2], -offset[1]], camera).lower())
    cmds.append(
        {
            "type": "set_animation",
            "path": "",
            "animations": [
                {
                    "path": path.lower(),
                    "clip": {"fps": anim.fps, "name": "default", "tracks": tracks},
                }
                for path, tracks in clips
            ],
            "options": {"play": True, "repetitions": 1},
        }
    )
    return _numbered_uuids(cmds)


def _numbered_uuids(cmds: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The commands with meshcat's time-based object ids replaced by numbered ones.

    meshcat names every geometry, material and object by ``uuid1`` (clock and host); the
    viewer only needs them unique within the scene, so the same walk gives the same page.
    """
    ids: dict[str, str] = {}

    def collect(value: Any) -> None:
        if isinstance(value, dict):
            if isinstance(value.get("uuid"), str):
                ids.setdefault(value["uuid"], str(uuid.UUID(int=len(ids) + 1)))
            for v in value.values():
                collect(v)
        elif isinstance(value, list):
            for v in value:
                collect(v)

    def renamed(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: renamed(v) for k, v in value.items()}
        if isinstance(value, list):
            return [renamed(v) for v in value]
        return ids.get(value, value) if isinstance(value, str) else value

    collect(cmds)
    return [renamed(c) for c in cmds]


def _ground(anim: WalkAnimation) -> list[dict[str, Any]]:
    """The ground: a slab under the walk's extent and a grid on it."""
    margin = GROUND_MARGIN * anim.size
    lo = np.minimum(anim.stance.min(axis=0), anim.com.min(axis=0))[:2] - margin
    hi = np.maximum(anim.stance.max(axis=0), anim.com.max(axis=0))[:2] + margin
    lo, hi = np.floor(lo / GRID_SPACING) * GRID_SPACING, np.ceil(hi / GRID_SPACING) * GRID_SPACING
    thick = 0.02 * anim.size
    slab = mg.Box([hi[0] - lo[0], hi[1] - lo[1], thick])
    centre = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -thick / 2 - 1e-3 * anim.size]
    cmds = _solid(_path("ground"), slab, GROUND_COLOUR, _translation(centre))
    segments = []
    for x in np.arange(lo[0], hi[0] + GRID_SPACING / 2, GRID_SPACING):
        segments += [[x, lo[1], 0.0], [x, hi[1], 0.0]]
    for y in np.arange(lo[1], hi[1] + GRID_SPACING / 2, GRID_SPACING):
        segments += [[lo[0], y, 0.0], [hi[0], y, 0.0]]
    grid = mg.LineSegments(
        mg.PointsGeometry(np.array(segments).T), mg.LineBasicMaterial(color=GRID_COLOUR)
    )
    cmds.append(SetObject(grid, path=_path("ground_grid")).lower())
    return cmds


def _stance_overlay(anim: WalkAnimation) -> list[dict[str, Any]]:
    """A disc under the stance foot and, with a friction coefficient, its friction cone."""
    r = 3.0 * FOOT_RADIUS * anim.size
    disc = mg.Cylinder(1e-3 * anim.size, r)
    flat = np.eye(4)
    flat[:3, :3] = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0]).as_matrix()  # y axis -> z
    cmds = _solid(_path("stance", "disc"), disc, CONE_COLOUR, flat)
    if anim.friction is not None:
        h = 0.3 * anim.size  # cone |F_t| <= mu F_n, apex at the foot, axis the normal
        cone = mg.Cylinder(h, radiusTop=anim.friction * h, radiusBottom=0.0)
        T = flat.copy()
        T[2, 3] = h / 2
        cmds += _solid(_path("stance", "cone"), cone, CONE_COLOUR, T, opacity=0.35)
    return cmds


def _push_arrow(anim: WalkAnimation) -> list[dict[str, Any]]:
    """An arrow along the force whose tip is at the pushed point (the group's origin)."""
    assert anim.push is not None
    force = anim.push[0]
    direction = force / np.linalg.norm(force)
    length, r = 0.5 * anim.size, 0.025 * anim.size
    head = 4.0 * r
    tail, neck = -length * direction, -head * direction
    shaft = mg.Cylinder(length - head, r)
    cmds = _solid(_path("push", "shaft"), shaft, PUSH_COLOUR, _segment_matrix(tail, neck))
    cone = mg.Cylinder(head, radiusTop=0.0, radiusBottom=2.5 * r)
    cmds += _solid(_path("push", "head"), cone, PUSH_COLOUR, _segment_matrix(neck, 0 * neck))
    return cmds
