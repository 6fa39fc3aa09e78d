"""Gait-optimization settings: one frozen dataclass, read from TOML files and validated.

:class:`GaitOptions` holds every setting of :func:`synth.gaits.optimization.optimize_gait`
(the 14 constraint and mesh settings, joint bounds, the initial-guess hints and the
IPOPT settings). Robot data live in files, not in code:

- built-in models: ``synth/gaits/builtin/<model>.toml``;
- a user spec ``robot.toml``: ``robot.gait.toml`` beside it, or any file given with
  ``synth gait --options FILE``;
- every field may be omitted: :func:`default_options` derives the rest from the model
  (leg length, mass, coordinates), see the field list below.

File format (one ``[gait]`` table; units rad, m, s, N m)::

    [gait]
    speed = 0.6                      # average speed L / T, m/s
    step_time_bounds = [0.3, 1.0]    # bounds on the step time T, s
    n_intervals = 40                 # Hermite-Simpson intervals
    torque_limit = 150.0             # |u_j| <= this, N m
    mu = 0.5                         # friction coefficient of the cones
    clearance = 0.0                  # swing-foot height profile at mid-step, m
    scuff_window = [0.3, 0.7]        # kneeless walkers: no clearance inside (fractions of T)
    [gait.q_bounds]                  # per coordinate [lower, upper], rad (others: +-pi/2)
    qT = [-0.6, 0.4]
    [gait.guess]                     # initial-guess hints (all optional)
    start = { qT = -0.1, q1 = 0.3, q2 = -0.3 }   # post-impact pose, rad
    bump_joint = "qK2"               # joint given a sin(pi t / T) bump for clearance
    bump = -0.6                      # its amplitude, rad
    step_time = 0.55                 # T of the guess, s

The other fields (``grf_margin``, ``touchdown_rate``, ``liftoff_rate``, ``impulse_min``,
``tau_rate``, ``rate_limit``, ``regularization``, ``smoothing``, ``lateral_gap``,
``hessian``, ``max_iter``, ``tol``) are documented on :class:`GaitOptions`. Any error is
one :class:`GaitOptionsError` line ``<file>: gait.<field>: <problem>``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.persistence import DataFileError, settings_file

__all__ = [
    "DEFAULT_Q_BOUND",
    "FROUDE",
    "GUESS_STEP_LENGTH",
    "STEP_TIME_BOUNDS",
    "GaitGuess",
    "GaitOptions",
    "GaitOptionsError",
    "builtin_options_path",
    "default_options",
    "leg_length",
    "load_options",
    "options_for",
    "options_from_table",
    "spec_options_path",
]

#: Default joint range, rad, of a coordinate the options do not bound: +-pi/2 keeps
#: every link within a quarter turn of its zero pose (upright torso, legs down).
DEFAULT_Q_BOUND = math.pi / 2
#: Default speed as a Froude number v^2 / (g l): 0.05 is a slow walk (0.7 m/s for a 1 m
#: leg), where point-foot walkers with hip actuation have comfortable torque margins.
FROUDE = 0.05
#: Default step-time bounds in units of the pendulum time sqrt(l / g).
STEP_TIME_BOUNDS = (0.5, 3.0)
#: Default guess step length, in leg lengths.
GUESS_STEP_LENGTH = 0.4
#: Default swing-foot clearance of legs with knees, in leg lengths (2 cm for a 1 m leg).
CLEARANCE_FRACTION = 0.02
#: Rigid legs: no clearance asked for this fraction of the step around mid-stance.
RIGID_SCUFF_WINDOW = (0.25, 0.75)
#: Legs whose hip-to-foot distance varies less than this (relative) have no knees.
RIGID_LEG_RTOL = 1e-9


class GaitOptionsError(DataFileError):
    """A gait-options file or value is invalid: ``<file>: <field>: <problem>`` (one line)."""


@dataclass(frozen=True)
class GaitGuess:
    """Hints of the deterministic initial guess (see ``optimization.initial_guess``).

    Attributes:
        start: Post-impact pose ``(name, rad)`` pairs; ``None``: solved from the leg
            geometry (the pose nearest ``q = 0`` with the swing foot on the ground one
            guess step length behind the stance foot).
        bump_joint: Coordinate given a ``bump * sin(pi t / T)`` excursion (a swing knee);
            ``None``: no bump.
        bump: Amplitude of that excursion, rad.
        step_time: Step time of the guess, s; ``None``: guess step length / speed,
            clipped to the step-time bounds.
    """

    start: tuple[tuple[str, float], ...] | None = None
    bump_joint: str | None = None
    bump: float = 0.0
    step_time: float | None = None


@dataclass(frozen=True)
class GaitOptions:
    """Every setting of one gait optimization (immutable; ``replace`` makes a new one).

    Attributes:
        speed: Average speed ``L / T``, m/s.
        step_time_bounds: ``(T_min, T_max)``, s.
        n_intervals: Number ``N`` of Hermite-Simpson intervals.
        torque_limit: ``|u_j| <=`` this, N m.
        q_bounds: ``(name, lower, upper)`` per coordinate, rad (every coordinate).
        mu: Friction coefficient of the ground-reaction and impulse cones: a design
            value below the ground's 0.6 (``synth.gaits.closed_loop.FRICTION``), so that
            the exact closed-loop orbit, which differs slightly from the gait, stays
            inside the physical cone.
        grf_margin: Normal force ``F_z >= grf_margin * m g`` at every point.
        touchdown_rate: Swing-foot vertical velocity at touchdown ``<=`` this, m/s.
        liftoff_rate: Vertical velocity of the old stance foot just after the impact
            ``>=`` this, m/s.
        impulse_min: Normal impact impulse ``>=`` this, N s.
        clearance: Swing-foot height ``>= clearance (4 s (1 - s))^2``, ``s = t / T``, m.
        scuff_window: ``(s0, s1)``: no clearance constraint for ``s0 < t / T < s1``
            (kneeless walkers pass the swing foot through the ground near mid-stance;
            the simulator ignores those crossings); ``None``: everywhere.
        tau_rate: ``dtau/dt <= -tau_rate``, rad/s.
        rate_limit: ``|dq_i| <=`` this, rad/s.
        regularization: Weight of the mean squared normalized torque in the objective.
        smoothing: Weight of the torque-rate penalty in the objective.
        lateral_gap: 3D only: the swing foot stays this far on its own side, m; ``None``.
        guess: Initial-guess hints.
        hessian: IPOPT ``hessian_approximation``: ``"exact"`` or ``"limited-memory"``.
        max_iter: IPOPT iteration limit per phase.
        tol: IPOPT tolerance.
        source: Where the options came from (named in error messages).
    """

    speed: float
    step_time_bounds: tuple[float, float]
    q_bounds: tuple[tuple[str, float, float], ...]
    n_intervals: int = 60
    torque_limit: float = 150.0
    mu: float = 0.5
    grf_margin: float = 0.05
    touchdown_rate: float = -0.05
    liftoff_rate: float = 0.01
    impulse_min: float = 0.1
    clearance: float = 0.02
    scuff_window: tuple[float, float] | None = None
    tau_rate: float = 0.1
    rate_limit: float = 15.0
    regularization: float = 1e-2
    smoothing: float = 1e-3
    lateral_gap: float | None = None
    guess: GaitGuess = field(default_factory=GaitGuess)
    hessian: str = "exact"
    max_iter: int = 3000
    tol: float = 1e-8
    source: str = field(default="<options>", compare=False)

    def __post_init__(self) -> None:
        def bad(name: str, problem: str) -> GaitOptionsError:
            return GaitOptionsError(self.source, f"gait.{name}", problem)

        for name in ("speed", "torque_limit", "mu", "rate_limit", "tol"):
            if not getattr(self, name) > 0:
                raise bad(name, f"must be > 0, got {getattr(self, name)!r}")
        for name in ("grf_margin", "liftoff_rate", "impulse_min", "clearance", "tau_rate"):
            if not getattr(self, name) >= 0:
                raise bad(name, f"must be >= 0, got {getattr(self, name)!r}")
        for name in ("regularization", "smoothing"):
            if not getattr(self, name) >= 0:
                raise bad(name, f"must be >= 0, got {getattr(self, name)!r}")
        if not self.touchdown_rate < 0:
            raise bad("touchdown_rate", f"must be < 0 (descending), got {self.touchdown_rate!r}")
        lo, hi = self.step_time_bounds
        if not 0 < lo < hi:
            raise bad("step_time_bounds", f"need 0 < lower < upper, got [{lo}, {hi}]")
        if self.n_intervals < 2:
            raise bad("n_intervals", f"must be >= 2, got {self.n_intervals}")
        if self.max_iter < 1:
            raise bad("max_iter", f"must be >= 1, got {self.max_iter}")
        if self.hessian not in ("exact", "limited-memory"):
            raise bad("hessian", f"must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if self.scuff_window is not None:
            s0, s1 = self.scuff_window
            if not 0 <= s0 < s1 <= 1:
                raise bad("scuff_window", f"need 0 <= s0 < s1 <= 1, got [{s0}, {s1}]")
        if self.lateral_gap is not None and not self.lateral_gap >= 0:
            raise bad("lateral_gap", f"must be >= 0, got {self.lateral_gap!r}")
        for name, qlo, qhi in self.q_bounds:
            if not qlo < qhi:
                raise bad(f"q_bounds.{name}", f"need lower < upper, got [{qlo}, {qhi}]")
        g = self.guess
        if g.step_time is not None and not g.step_time > 0:
            raise bad("guess.step_time", f"must be > 0, got {g.step_time!r}")

    # ------------------------------------------------------------------ access
    def replace(self, **changes: Any) -> GaitOptions:
        """A copy with ``changes`` (validated again); ``None`` values are ignored."""
        kept = {k: v for k, v in changes.items() if v is not None}
        for key in kept:
            if key not in {f.name for f in dataclasses.fields(self)}:
                raise GaitOptionsError(self.source, f"gait.{key}", "unknown option")
        if "step_time_bounds" in kept:
            kept["step_time_bounds"] = tuple(float(v) for v in kept["step_time_bounds"])
        return dataclasses.replace(self, **kept)

    def bounds(self, coordinates: tuple[str, ...] | list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint bounds in the order of ``coordinates``, rad."""
        table = {n: (lo, hi) for n, lo, hi in self.q_bounds}
        missing = [c for c in coordinates if c not in table]
        if missing:
            raise GaitOptionsError(self.source, "gait.q_bounds", f"no bounds for {missing}")
        return (
            np.array([table[c][0] for c in coordinates]),
            np.array([table[c][1] for c in coordinates]),
        )

    def check_model(self, model: GeneratedModel) -> None:
        """Raise a one-line error if a name does not belong to ``model``."""
        names = set(model.coordinates)
        for name, _, _ in self.q_bounds:
            if name not in names:
                raise GaitOptionsError(
                    self.source,
                    f"gait.q_bounds.{name}",
                    f"not a coordinate of {model.name} (have {', '.join(model.coordinates)})",
                )
        g = self.guess
        for name, _ in g.start or ():
            if name not in names:
                raise GaitOptionsError(
                    self.source, f"gait.guess.start.{name}", f"not a coordinate of {model.name}"
                )
        if g.bump_joint is not None and g.bump_joint not in names:
            raise GaitOptionsError(
                self.source, "gait.guess.bump_joint", f"not a coordinate of {model.name}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain values as stored in a gait file's ``options``."""
        return {
            "speed": self.speed,
            "step_time_bounds": list(self.step_time_bounds),
            "n_intervals": self.n_intervals,
            "mu": self.mu,
            "torque_limit": self.torque_limit,
            "grf_margin": self.grf_margin,
            "touchdown_rate": self.touchdown_rate,
            "liftoff_rate": self.liftoff_rate,
            "impulse_min": self.impulse_min,
            "clearance": self.clearance,
            "scuff_window": None if self.scuff_window is None else list(self.scuff_window),
            "tau_rate": self.tau_rate,
            "rate_limit": self.rate_limit,
            "regularization": self.regularization,
            "smoothing": self.smoothing,
            "lateral_gap": self.lateral_gap,
            "q_bounds": {n: [lo, hi] for n, lo, hi in self.q_bounds},
            "hessian": self.hessian,
            "source": self.source,
        }


# ---------------------------------------------------------------------- defaults
def leg_length(model: GeneratedModel) -> float:
    """Hip height above the stance foot at ``q = 0`` (m): the model's leg length."""
    domain = model.domains[0]
    hip = {d["name"]: d for d in model.meta["domains"]}[domain]["hip"]
    return float(model.points(domain, np.zeros(model.n_q))[hip][2])


def rigid_legs(model: GeneratedModel) -> bool:
    """Whether the swing foot keeps its distance from the hip in every pose (no knees).

    Such a leg cannot lift its foot as it swings past the stance leg: near mid-stance
    the foot passes through the ground, so no clearance can be asked of it there.
    Decided on seeded random poses (``+-0.5`` rad in every coordinate).
    """
    domain = model.domains[0]
    meta = {d["name"]: d for d in model.meta["domains"]}[domain]
    poses = np.random.default_rng(0).uniform(-0.5, 0.5, (8, model.n_q))
    reach = []
    for q in poses:
        points = model.points(domain, q)
        reach.append(float(np.linalg.norm(points[meta["swing"]] - points[meta["hip"]])))
    return float(np.ptp(reach)) <= RIGID_LEG_RTOL * max(reach)


def default_options(model: GeneratedModel, source: str = "<defaults>") -> GaitOptions:
    """Options derived from the model alone (leg length, coordinates, knees).

    Speed from the Froude number ``FROUDE``, step-time bounds ``STEP_TIME_BOUNDS``
    pendulum times, every joint within ``+-DEFAULT_Q_BOUND``, torque limit ``m g l / 2``,
    the guess pose solved from the leg geometry. Legs with knees keep the swing foot
    ``CLEARANCE_FRACTION`` of the leg length above the ground; rigid legs
    (:func:`rigid_legs`) get no clearance and the scuff window ``RIGID_SCUFF_WINDOW``
    around mid-stance. The rest are the dataclass defaults.
    """
    length = leg_length(model)
    g = float(model.meta["gravity"])
    tp = math.sqrt(length / g)
    rigid = rigid_legs(model)
    return GaitOptions(
        clearance=0.0 if rigid else round(CLEARANCE_FRACTION * length, 3),
        scuff_window=RIGID_SCUFF_WINDOW if rigid else None,
        speed=round(math.sqrt(FROUDE * g * length), 3),
        step_time_bounds=(round(STEP_TIME_BOUNDS[0] * tp, 3), round(STEP_TIME_BOUNDS[1] * tp, 3)),
        q_bounds=tuple((c, -DEFAULT_Q_BOUND, DEFAULT_Q_BOUND) for c in model.coordinates),
        torque_limit=round(0.5 * model.total_mass * g * length, 1),
        source=source,
    )


# ---------------------------------------------------------------------- files
_FLOATS = (
    "speed",
    "torque_limit",
    "mu",
    "grf_margin",
    "touchdown_rate",
    "liftoff_rate",
    "impulse_min",
    "clearance",
    "tau_rate",
    "rate_limit",
    "regularization",
    "smoothing",
    "lateral_gap",
    "tol",
)
_INTS = ("n_intervals", "max_iter")
_PAIRS = ("step_time_bounds", "scuff_window")
_TABLES = ("q_bounds", "guess")


def _number(source: str, where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise GaitOptionsError(source, where, f"must be a finite number, got {value!r}")
    return float(value)


def _pair(source: str, where: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise GaitOptionsError(source, where, f"must be a list [lower, upper], got {value!r}")
    return _number(source, where, value[0]), _number(source, where, value[1])


def options_from_table(
    table: Mapping[str, Any], model: GeneratedModel, source: str = "<options>"
) -> GaitOptions:
    """Options from a parsed ``[gait]`` table over :func:`default_options` of ``model``.

    Raises:
        GaitOptionsError: An unknown, mistyped or out-of-range field (one line).
    """
    known = set(_FLOATS) | set(_INTS) | set(_PAIRS) | set(_TABLES) | {"hessian"}
    for key in table:
        if key not in known:
            raise GaitOptionsError(source, f"gait.{key}", f"unknown field (known: {sorted(known)})")
    base = default_options(model, source)
    values: dict[str, Any] = {}
    for key in _FLOATS:
        if key in table:
            values[key] = _number(source, f"gait.{key}", table[key])
    for key in _INTS:
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, int):
                raise GaitOptionsError(source, f"gait.{key}", f"must be an integer, got {v!r}")
            values[key] = v
    for key in _PAIRS:
        if key in table:
            values[key] = _pair(source, f"gait.{key}", table[key])
    if "hessian" in table:
        if not isinstance(table["hessian"], str):
            raise GaitOptionsError(source, "gait.hessian", "must be a string")
        values["hessian"] = table["hessian"]
    bounds = {n: (lo, hi) for n, lo, hi in base.q_bounds}
    qb = table.get("q_bounds", {})
    if not isinstance(qb, dict):
        raise GaitOptionsError(source, "gait.q_bounds", "must be a table name = [lower, upper]")
    for name, value in qb.items():
        if name not in bounds:
            raise GaitOptionsError(
                source,
                f"gait.q_bounds.{name}",
                f"not a coordinate of {model.name} (have {', '.join(model.coordinates)})",
            )
        bounds[name] = _pair(source, f"gait.q_bounds.{name}", value)
    values["q_bounds"] = tuple((n, lo, hi) for n, (lo, hi) in bounds.items())
    values["guess"] = _guess(source, table.get("guess", {}), model)
    try:
        options = dataclasses.replace(base, **values)
    except TypeError as exc:  # pragma: no cover - guarded by the key check above
        raise GaitOptionsError(source, "gait", str(exc)) from None
    options.check_model(model)
    return options


def _guess(source: str, table: Any, model: GeneratedModel) -> GaitGuess:
    if not isinstance(table, dict):
        raise GaitOptionsError(source, "gait.guess", "must be a table")
    known = {"start", "bump_joint", "bump", "step_time"}
    for key in table:
        if key not in known:
            raise GaitOptionsError(source, f"gait.guess.{key}", f"unknown field ({sorted(known)})")
    start = None
    if "start" in table:
        raw = table["start"]
        if not isinstance(raw, dict):
            raise GaitOptionsError(source, "gait.guess.start", "must be a table name = rad")
        start = tuple((str(n), _number(source, f"gait.guess.start.{n}", v)) for n, v in raw.items())
    joint = table.get("bump_joint")
    if joint is not None and not isinstance(joint, str):
        raise GaitOptionsError(source, "gait.guess.bump_joint", "must be a coordinate name")
    bump = _number(source, "gait.guess.bump", table["bump"]) if "bump" in table else 0.0
    step_time = (
        _number(source, "gait.guess.step_time", table["step_time"])
        if "step_time" in table
        else None
    )
    return GaitGuess(start=start, bump_joint=joint, bump=bump, step_time=step_time)


def load_options(path: str | Path, model: GeneratedModel) -> GaitOptions:
    """Read a gait-options TOML file (a ``[gait]`` table) for ``model``.

    Raises:
        GaitOptionsError: Unreadable file, invalid TOML, or an invalid field (one line
            naming the file and the field).
    """
    path = Path(path)
    source = str(path.absolute())
    try:
        text = path.read_text()
    except OSError as exc:
        raise GaitOptionsError(source, "file", f"cannot read ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GaitOptionsError(source, "<toml>", str(exc).splitlines()[0]) from None
    unknown = [k for k in data if k != "gait"]
    if unknown:
        raise GaitOptionsError(source, unknown[0], "unknown table (only [gait])")
    table = data.get("gait")
    if not isinstance(table, dict):
        raise GaitOptionsError(source, "gait", "missing [gait] table")
    return options_from_table(table, model, source)


def builtin_options_path(name: str) -> Path:
    """``synth/gaits/builtin/<name>.toml``: the shipped options of a built-in model."""
    return Path(str(resources.files("synth.gaits"))) / "builtin" / f"{name}.toml"


def spec_options_path(spec: str | Path) -> Path:
    """``robot.gait.toml`` beside a spec ``robot.toml``."""
    spec = Path(spec)
    return spec.with_name(f"{spec.stem}.gait.toml")


def options_for(
    model: GeneratedModel, path: str | Path | None = None, spec: str | Path | None = None
) -> GaitOptions:
    """The options of ``model``, looked up in one order for built-in models and specs.

    1. ``path`` (``--options FILE``), if given;
    2. ``<spec>.gait.toml`` beside the robot's ``spec`` TOML, if there is one;
    3. ``synth/gaits/builtin/<model name>.toml``, if there is one;
    4. :func:`default_options` derived from the model.
    """
    beside = None if spec is None else spec_options_path(spec)
    file = settings_file(path, beside, builtin_options_path(model.name))
    return default_options(model) if file is None else load_options(file, model)
