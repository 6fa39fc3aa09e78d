"""Periodic gait data: a period-one symmetric gait of a generated hybrid model, as JSON.

A :class:`Gait` holds one step of the FIRST domain of a model's cycle (e.g. the right
stance ``R`` of ``biped3d``, the single domain ``stance`` of ``fivelink``) on a time grid,
plus the symmetry that closes the orbit: with ``Delta`` the impact of the first domain
(including the relabelling into the next domain's coordinates),

    Delta(x(T)) = S_x x(0),

so the next step is the image of this one under ``S_x`` (for ``biped3d`` the left step is
the mirror of the right step; for ``fivelink`` the impact already swaps the legs and
``S_x`` is the identity).

Grid and interpolation (``interpolation = "hermite-simpson"``): the ``K = 2 N + 1`` times
``t`` are the ``N + 1`` collocation nodes ``t_0 = 0 < t_2 < ... < t_2N = T`` and the ``N``
interval midpoints ``t_(2i+1)`` between them. On each interval ``[t_2i, t_2i+2]`` the
torque ``u(t)`` is the quadratic through ``u_2i, u_2i+1, u_2i+2`` (the collocation's
own control interpolant, evaluated by :meth:`Gait.u_at`); the collocation's state
interpolant is the cubic Hermite of ``x_2i, x_2i+2`` and the derivatives ``f = (dq, ddq)``
there, with ``ddq = model.ddq(domain, q, dq, u)`` recoverable at any grid point.

Units and shapes: ``t`` (K,) s; ``x`` (K, n_x) with ``x = (q, dq)``, rad and rad/s; ``u``
(K, n_u) N m; ``step_time`` s; ``step_length`` m; ``speed`` m/s; ``cmt`` dimensionless;
``symmetry`` (n_x, n_x).

Files are deterministic JSON text: fixed key order, floats written with ``repr`` (so they
round-trip exactly), one matrix row per line, written atomically. :meth:`Gait.load`
reads them with :func:`synth.persistence.read_record` (the field annotations state each
field's type and range) and checks that the fields agree with each other; it raises a
one-line :class:`GaitFileError` (a ``SynthError`` and ``ValueError``) naming the file
and the field on malformed files and, if asked, on a model-hash mismatch.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.persistence import (
    NON_EMPTY,
    DataFileError,
    Finite,
    Matrix,
    Rule,
    Vector,
    file_fields,
    model_file,
    plain,
    read_json,
    read_record,
    record_hash,
    write_json,
)

__all__ = [
    "FORMAT_VERSION",
    "Gait",
    "GaitFileError",
    "gait_path",
    "load_gait",
    "stored_gait",
]

#: Version of the JSON layout written by :meth:`Gait.save`.
FORMAT_VERSION = 1

Array = np.ndarray
#: A non-empty string field.
Name = Annotated[str, NON_EMPTY]
#: A step time: finite and positive, s.
Duration = Annotated[Finite, Rule(lambda v: v > 0, "must be > 0")]


class GaitFileError(DataFileError):
    """A gait file is malformed or does not belong to the expected model (one line)."""


@dataclass
class Gait:
    """A period-one symmetric gait: one step of the first domain plus its impact.

    Attributes:
        model: Name of the generated model (e.g. ``"biped3d"``).
        model_hash: Content hash of the generated model (``model.meta["hash"]``).
        domains: The domain sequence of one period of the model's cycle, first domain
            first (e.g. ``["R", "L"]``); the data describe ``domains[0]``.
        t: Times of the grid, ``(K,)`` s, from 0 to ``step_time`` (nodes and midpoints,
            see the module docstring).
        x: States ``x = (q, dq)`` at ``t``, ``(K, n_x)``, rad and rad/s.
        u: Joint torques at ``t``, ``(K, n_u)``, N m, in the order of ``model.actuated``.
        step_time: Duration ``T`` of the step, s.
        step_length: Forward (+y) position of the swing foot relative to the stance foot
            at touchdown, m.
        speed: Average forward speed ``step_length / step_time``, m/s.
        cmt: Cost of mechanical transport ``int_0^T sum_j |u_j dq_j| dt / (m g L)``
            (dimensionless), with ``dq_j`` the actuated joint rates, ``m`` the total mass,
            ``g`` gravity and ``L`` the step length.
        symmetry: ``S_x`` with ``Delta(x(T)) = S_x x(0)``, ``(n_x, n_x)``.
        interpolation: How ``x`` and ``u`` are interpolated between the grid points
            (``"hermite-simpson"``).
        options: The constraint settings of the optimization (margins, bounds, mu, ...).
        solver: Solver statistics: ``seconds`` (wall time, s), ``iterations``,
            ``constraint_violation`` (final max violation), ``status``, ...
        verification: Results of the open-loop re-integration (periodicity error, ...).
    """

    model: Name
    model_hash: Name
    domains: Annotated[list[Name], NON_EMPTY]
    t: Vector
    x: Matrix
    u: Matrix
    step_time: Duration
    step_length: Finite
    speed: Finite
    cmt: Finite
    symmetry: Matrix
    interpolation: Literal["hermite-simpson"] = "hermite-simpson"
    options: dict[str, Any] = field(default_factory=dict)
    solver: dict[str, Any] = field(default_factory=dict)
    verification: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------ shapes
    @property
    def n_x(self) -> int:
        """Number of states."""
        return int(self.x.shape[1])

    @property
    def n_q(self) -> int:
        """Number of coordinates, ``n_x / 2``."""
        return self.n_x // 2

    @property
    def n_u(self) -> int:
        """Number of inputs."""
        return int(self.u.shape[1])

    @property
    def n_intervals(self) -> int:
        """Number of collocation intervals ``N`` (``K = 2 N + 1`` grid points)."""
        return (len(self.t) - 1) // 2

    @property
    def nodes(self) -> slice:
        """Slice of the grid selecting the collocation nodes (every other point)."""
        return slice(0, None, 2)

    @property
    def x0(self) -> Array:
        """Initial state (just after the previous impact), ``(n_x,)``."""
        return np.asarray(self.x[0])

    @property
    def xT(self) -> Array:
        """State just before the impact, ``(n_x,)``."""
        return np.asarray(self.x[-1])

    # ------------------------------------------------------------------ interpolation
    def u_at(self, t: float) -> Array:
        """Torque interpolant at time ``t`` (s), ``(n_u,)`` N m.

        Piecewise quadratic through the node, midpoint and node of each interval (the
        Hermite-Simpson control); ``t`` is clipped to ``[0, step_time]``.
        """
        tt = float(np.clip(t, self.t[0], self.t[-1]))
        i = min(int(np.searchsorted(self.t[::2], tt, side="right")) - 1, self.n_intervals - 1)
        i = max(i, 0)
        t0, t1 = self.t[2 * i], self.t[2 * i + 2]
        s = (tt - t0) / (t1 - t0)
        u0, um, u1 = self.u[2 * i], self.u[2 * i + 1], self.u[2 * i + 2]
        result: Array = (
            2.0 * (s - 0.5) * (s - 1.0) * u0 - 4.0 * s * (s - 1.0) * um + 2.0 * s * (s - 0.5) * u1
        )
        return result

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """The JSON object (plain lists and floats), keys in file order."""
        return {
            "format": FORMAT_VERSION,
            "model": self.model,
            "model_hash": self.model_hash,
            "domains": list(self.domains),
            "interpolation": self.interpolation,
            "step_time": float(self.step_time),
            "step_length": float(self.step_length),
            "speed": float(self.speed),
            "cmt": float(self.cmt),
            "t": [float(v) for v in self.t],
            "x": [[float(v) for v in row] for row in self.x],
            "u": [[float(v) for v in row] for row in self.u],
            "symmetry": [[float(v) for v in row] for row in self.symmetry],
            "options": plain(self.options),
            "solver": plain(self.solver),
            "verification": plain(self.verification),
        }

    @property
    def fingerprint(self) -> str:
        """Hash of what the gait is (model, trajectory, options), not of how long it took.

        The orbit records it (``gait_hash``); a re-optimized gait with other numbers or
        options makes that orbit stale. The solver's timings and the options file's
        path are left out, so the same optimization run twice has one fingerprint.
        """
        record = self.to_dict()
        del record["solver"]
        record["options"] = {k: v for k, v in record["options"].items() if k != "source"}
        return record_hash(record)

    def same_options(self, options: dict[str, Any], defaults: dict[str, Any] | None = None) -> bool:
        """Whether this gait was optimized with ``options`` (``GaitOptions.to_dict()``).

        ``defaults`` (``to_dict()`` of the options with every optional field at its
        default): an option missing from this gait's record was added after it was
        written, and the gait was made with its default (an option is added with the
        default that keeps the old behaviour).
        """
        missing = {k: v for k, v in plain(defaults or {}).items() if k not in self.options}
        ours = {k: v for k, v in {**missing, **self.options}.items() if k != "source"}
        return ours == {k: v for k, v in plain(options).items() if k != "source"}

    def save(self, path: str | Path) -> Path:
        """Write the gait as deterministic JSON text; returns the path."""
        path = Path(path)
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: Any, source: str = "<gait>") -> Gait:
        """Validate a parsed JSON object (:meth:`to_dict`'s) and build the gait.

        Raises:
            GaitFileError: On a missing, mistyped or inconsistent field.
        """
        values = file_fields(data, source, (FORMAT_VERSION,), GaitFileError, "gait")
        gait = read_record(cls, values, source, error=GaitFileError)
        gait._check_grid(source)
        return gait

    def _check_grid(self, source: str) -> None:
        """Refuse (one line) a grid, shape or speed that disagrees with the other fields."""
        t, k = self.t, len(self.t)
        if k < 3 or k % 2 == 0:
            raise GaitFileError(source, "t", f"needs an odd number >= 3 of points, got {k}")
        if not np.all(np.diff(t) > 0):
            raise GaitFileError(source, "t", "must be strictly increasing")
        if abs(t[0]) > 1e-12 or abs(t[-1] - self.step_time) > 1e-9 * max(1.0, t[-1]):
            raise GaitFileError(source, "t", "must run from 0 to step_time")
        x, u, sym = self.x, self.u, self.symmetry
        if x.shape[0] != k or x.shape[1] < 2 or x.shape[1] % 2:
            raise GaitFileError(source, "x", f"must have shape ({k}, 2 n_q), got {x.shape}")
        if u.shape[0] != k:
            raise GaitFileError(source, "u", f"must have {k} rows (one per time), got {u.shape}")
        n_x = x.shape[1]
        if sym.shape != (n_x, n_x):
            raise GaitFileError(source, "symmetry", f"must be ({n_x}, {n_x}), got {sym.shape}")
        speed = self.step_length / self.step_time
        if abs(speed - self.speed) > 1e-9 * max(1.0, abs(speed)):
            raise GaitFileError(source, "speed", "must equal step_length / step_time")

    @classmethod
    def load(cls, path: str | Path, *, model_hash: str | None = None) -> Gait:
        """Read a gait file written by :meth:`save`.

        Args:
            path: The JSON file.
            model_hash: If given, the file's ``model_hash`` must equal it.

        Raises:
            GaitFileError: One line naming the file and field, on unreadable or malformed
                files and on a hash mismatch.
        """
        source = str(path)
        gait = cls.from_dict(read_json(path, GaitFileError), source)
        if model_hash is not None and gait.model_hash != model_hash:
            raise GaitFileError(
                source,
                "model_hash",
                f"gait was optimized for model hash {gait.model_hash[:12]}..., "
                f"the model has {model_hash[:12]}...",
                refresh="gait",
            )
        return gait


def gait_path(model: GeneratedModel, *, write: bool = False) -> Path:
    """The gait file ``gait.json`` of a generated model, to read or to ``write``.

    :func:`synth.persistence.model_file`: the package's own folder in a source tree, the
    user data folder for an installed package.
    """
    return model_file(model.package_dir, "gait.json", write=write)


def load_gait(model: GeneratedModel, *, check_hash: bool = True) -> Gait:
    """Load the saved gait of a generated model (a ``modelgen.runtime.GeneratedModel``).

    Args:
        model: The generated model, e.g. ``generated.biped3d.model``.
        check_hash: Require that the gait was optimized for this model's content hash.

    Raises:
        GaitFileError: The file is missing, malformed or for another model version.
    """
    gait = Gait.load(gait_path(model), model_hash=model.meta["hash"] if check_hash else None)
    if gait.model != model.name:
        raise GaitFileError(
            str(gait_path(model)), "model", f"is {gait.model!r}, expected {model.name!r}"
        )
    return gait


def stored_gait(model: GeneratedModel, options: Any) -> Gait | None:
    """The stored gait if it was optimized for this model build with these options.

    Args:
        model: The generated model.
        options: The gait options (:class:`synth.gaits.options.GaitOptions`).

    Returns:
        The gait, or ``None`` when there is none, it is unreadable, or it is stale.
    """
    if not gait_path(model).is_file():
        return None
    try:
        gait = Gait.load(gait_path(model), model_hash=model.meta["hash"])
    except GaitFileError:
        return None
    # the options' own required fields, every other field at its default
    required = {
        f.name: getattr(options, f.name)
        for f in fields(options)
        if f.default is MISSING and f.default_factory is MISSING
    }
    defaults = type(options)(**required).to_dict()
    return gait if gait.same_options(options.to_dict(), defaults) else None
