"""The closed-loop periodic orbit as a value and as a file.

:class:`ClosedLoopOrbit` is the one orbit type: the virtual-constraint controller whose
q*(tau) was re-interpolated from the orbit (so that the orbit holds for every output
matrix xi, paper Assumption 4), the post-impact state ``x0`` of the first domain, the
step time, and the errors measured when it was computed. It is computed by
:func:`synth.gaits.closed_loop.closed_loop_orbit`; :func:`save_orbit` writes its
:class:`OrbitRecord` (every field, the controller as its q*(tau) and gains) to
``orbit.json`` beside the model and :func:`load_orbit` reads it back
(:func:`synth.persistence.read_record`), rebuilding the controller. An orbit file
records the gait it was computed from (``gait_hash``) and the model build
(``model_hash``); a stale one is refused with :class:`OrbitFileError` naming the command
that refreshes it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import PhaseCurve, VirtualConstraintController
from synth.cycle import curves_for_cycle, domain_cycle, xi_for_cycle
from synth.gaits.gait import Gait, gait_path
from synth.gaits.phase import PhaseFit
from synth.persistence import (
    DataFileError,
    Matrix,
    Vector,
    file_fields,
    model_file,
    plain,
    read_json,
    read_record,
    write_json,
)
from synth.sim.hybrid import simulate

__all__ = [
    "DEFAULT_DEGREE",
    "ClosedLoopOrbit",
    "ORBIT_FILE",
    "ORBIT_FORMAT",
    "OrbitFileError",
    "OrbitRecord",
    "load_orbit",
    "orbit_path",
    "save_orbit",
    "stored_orbit",
]

#: Degree of the Chebyshev series of q*(tau) of an orbit computed without a given degree.
DEFAULT_DEGREE = 60
#: Integration tolerances of every orbit computation (DOP853).
ORBIT_RTOL = 1e-12
ORBIT_ATOL = 1e-12
#: Version of the JSON layout written by :func:`save_orbit`.
ORBIT_FORMAT = 1


class OrbitFileError(DataFileError):
    """An orbit file is unreadable, malformed or made for another build (one line)."""


@dataclass(frozen=True, eq=False)
class ClosedLoopOrbit:
    """An exact period-one orbit of the closed loop and the controller that holds it.

    The one orbit type: :func:`~synth.gaits.closed_loop.closed_loop_orbit` computes it,
    :func:`save_orbit` writes it and :func:`load_orbit` reads it back (the file holds
    every field; the controller is rebuilt from the stored q*(tau) and gains). The two
    exactness measures (a) and (b) are those of
    :func:`~synth.gaits.closed_loop.measure_exactness`.

    Attributes:
        controller: Virtual-constraint controller with q*(tau) taken from the orbit.
        domain: First domain of the cycle.
        x0: Post-impact state on the orbit at the start of ``domain`` ``(n_x,)``.
        step_time: Duration of one step (s); a stride is one step per domain.
        fit: Interpolation of q*(tau) from the orbit (errors measured).
        newton_residuals: ||P(x) - x||_inf per Newton iteration.
        periodicity_error: (a) ||P_stride(x0) - x0||_inf / ||x||_inf over the orbit.
        invariance_error: (b) max |Gamma(x*(t), xi) - u*(t)| / max |u*| over seeded xi.
        decoupling_rcond: Smallest reciprocal condition number of L_g L_f z on the orbit.
        gait_hash: :attr:`synth.gaits.gait.Gait.fingerprint` of the gait it was computed
            from (``load_orbit`` refuses the orbit once the stored gait has changed).
    """

    controller: VirtualConstraintController
    domain: str
    x0: np.ndarray
    step_time: float
    fit: PhaseFit
    newton_residuals: tuple[float, ...]
    periodicity_error: float = float("nan")
    invariance_error: float = float("nan")
    decoupling_rcond: float = float("nan")
    gait_hash: str = ""

    @property
    def model(self) -> GeneratedModel:
        """The model of the controller."""
        return self.controller.model

    @property
    def step_times(self) -> tuple[float, ...]:
        """Duration of each step of the cycle from ``domain`` (s), one per domain."""
        return (self.step_time,) * len(domain_cycle(self.model, self.domain))

    def samples(self, count: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, x, u)`` on the first step by re-simulating from ``x0`` (s, state, N m)."""
        run = simulate(
            model=self.controller.model,
            controller=self.controller,
            domain=self.domain,
            x0=self.x0,
            rtol=ORBIT_RTOL,
            atol=ORBIT_ATOL,
        )
        step = run.steps[0]
        t = np.linspace(step.t_start, step.t_impact, count)
        x = np.array([step.trajectory(tk) for tk in t])
        u = np.array([self.controller.control(self.domain, xk) for xk in x])
        return t - step.t_start, x, u

    @functools.cached_property
    def peak_torque(self) -> float:
        """``max |u*|`` over the first step's :meth:`samples`, N m (computed once)."""
        return float(np.max(np.abs(self.samples()[2])))

    @property
    def record(self) -> dict[str, Any]:
        """The JSON object of the orbit file: ``format`` and the :class:`OrbitRecord`."""
        return {"format": ORBIT_FORMAT, **plain(OrbitRecord.of(self))}


@dataclass(frozen=True, eq=False)
class OrbitRecord:
    """The fields of an orbit file, in file order (:attr:`ClosedLoopOrbit.record`).

    The controller is stored as its q*(tau) (the Chebyshev series of
    :class:`~synth.control.virtual_constraints.PhaseCurve`) and output gains; the other
    fields are those of :class:`ClosedLoopOrbit` and its :class:`PhaseFit`.

    Attributes:
        model: Model name. model_hash: ``model.meta["hash"]`` of the build.
        gait_hash: The gait's fingerprint. domain: First domain of the cycle.
        x0: Post-impact state ``(n_x,)``. step_time: Duration of one step, s.
        tau_start, tau_end: Phase range of q*(tau), rad.
        degree: Degree of the series (``coefficients`` has ``degree + 1`` columns).
        coefficients: Chebyshev coefficients ``(n_q, degree + 1)``.
        gains: Output gains ``(k0, k1)``.
        fit_max_error, fit_max_velocity_error, min_phase_rate: The :class:`PhaseFit`.
        newton_residuals, periodicity_error, invariance_error, decoupling_rcond: As
            :class:`ClosedLoopOrbit`.
    """

    model: str
    model_hash: str
    gait_hash: str
    domain: str
    x0: Vector
    step_time: float
    tau_start: float
    tau_end: float
    degree: int
    coefficients: Matrix
    gains: tuple[float, float]
    fit_max_error: float
    fit_max_velocity_error: float
    min_phase_rate: float
    newton_residuals: tuple[float, ...]
    periodicity_error: float
    invariance_error: float
    decoupling_rcond: float

    @classmethod
    def of(cls, orbit: ClosedLoopOrbit) -> Self:
        """The record of ``orbit`` (plain floats)."""
        model = orbit.controller.model
        curve = orbit.fit.curve
        k0, k1 = (float(g) for g in orbit.controller.gains)
        return cls(
            model=model.name,
            model_hash=model.meta["hash"],
            gait_hash=orbit.gait_hash,
            domain=orbit.domain,
            x0=np.asarray(orbit.x0, dtype=float),
            step_time=float(orbit.step_time),
            tau_start=float(curve.tau_start),
            tau_end=float(curve.tau_end),
            degree=curve.degree,
            coefficients=np.asarray(curve.coefficients, dtype=float),
            gains=(k0, k1),
            fit_max_error=float(orbit.fit.max_error),
            fit_max_velocity_error=float(orbit.fit.max_velocity_error),
            min_phase_rate=float(orbit.fit.min_phase_rate),
            newton_residuals=tuple(float(r) for r in orbit.newton_residuals),
            periodicity_error=float(orbit.periodicity_error),
            invariance_error=float(orbit.invariance_error),
            decoupling_rcond=float(orbit.decoupling_rcond),
        )

    def orbit(self, model: GeneratedModel, source: str) -> ClosedLoopOrbit:
        """The orbit of this record on ``model``, its controller rebuilt (inverse of :meth:`of`).

        Raises:
            OrbitFileError: ``<source>: <field>: <problem>`` for a record of another build
                or gait, or one whose shapes do not fit ``model``.
        """
        self._check_lineage(model, source)
        if self.domain not in model.domains:
            raise OrbitFileError(
                source, "domain", f"{self.domain!r} is not a domain of {model.name}"
            )
        if self.x0.shape != (model.n_x,):
            raise OrbitFileError(source, "x0", f"need {model.n_x} entries")
        if self.coefficients.shape[0] != model.n_q:
            raise OrbitFileError(source, "coefficients", f"need {model.n_q} rows of equal length")
        if self.tau_end == self.tau_start:
            raise OrbitFileError(source, "tau_end", "must differ from tau_start")
        curve = PhaseCurve(self.tau_start, self.tau_end, self.coefficients)
        if self.degree != curve.degree:
            raise OrbitFileError(
                source, "degree", f"is not that of the coefficients ({curve.degree})"
            )
        controller = VirtualConstraintController(
            model=model,
            curves=curves_for_cycle(model, self.domain, curve),
            xi=xi_for_cycle(model, self.domain, model.B.T),
            gains=self.gains,
        )
        fit = PhaseFit(
            curve=curve,
            max_error=self.fit_max_error,
            max_velocity_error=self.fit_max_velocity_error,
            min_phase_rate=self.min_phase_rate,
        )
        return ClosedLoopOrbit(
            controller=controller,
            domain=self.domain,
            x0=self.x0,
            step_time=self.step_time,
            fit=fit,
            newton_residuals=self.newton_residuals,
            periodicity_error=self.periodicity_error,
            invariance_error=self.invariance_error,
            decoupling_rcond=self.decoupling_rcond,
            gait_hash=self.gait_hash,
        )

    def _check_lineage(self, model: GeneratedModel, source: str) -> None:
        """Refuse an orbit of another model build or gait (stale: ``synth orbit`` refreshes)."""
        if self.model_hash != model.meta["hash"]:
            raise OrbitFileError(
                source, "model_hash", f"made for another build of {model.name}", refresh="orbit"
            )
        if len(self.gait_hash) != 64:
            raise OrbitFileError(
                source, "gait_hash", "must be the gait's 64-digit hash", refresh="orbit"
            )
        gait_file = gait_path(model)
        if gait_file.is_file() and Gait.load(gait_file).fingerprint != self.gait_hash:
            raise OrbitFileError(
                source, "gait_hash", f"computed from another gait than {gait_file}", refresh="orbit"
            )


#: File name of a stored closed-loop orbit beside its generated model.
ORBIT_FILE = "orbit.json"


def orbit_path(model: GeneratedModel, *, write: bool = False) -> Path:
    """The orbit file of a generated model, to read or to ``write``.

    :func:`synth.persistence.model_file` of :data:`ORBIT_FILE`: the package's own folder
    in a source tree, the user data folder for an installed package.
    """
    return model_file(model.package_dir, ORBIT_FILE, write=write)


def save_orbit(orbit: ClosedLoopOrbit, path: Path | None = None) -> Path:
    """Write ``orbit`` as JSON (default :func:`orbit_path`); returns the path.

    The file is written atomically (a temporary file beside it, then ``os.replace``).
    """
    target = Path(path) if path is not None else orbit_path(orbit.controller.model, write=True)
    return write_json(target, orbit.record)


def stored_orbit(model: GeneratedModel) -> ClosedLoopOrbit | None:
    """The stored orbit if it was made for this model build from the stored gait.

    Returns:
        The orbit, or ``None`` when there is none or it is unreadable or stale.
    """
    if not orbit_path(model).is_file():
        return None
    try:
        return load_orbit(model)
    except OrbitFileError:
        return None


def load_orbit(model: GeneratedModel, path: Path | None = None) -> ClosedLoopOrbit:
    """Read an orbit written by :func:`save_orbit` and rebuild its controller.

    ``save_orbit(load_orbit(model, p), q)`` writes the same file as ``p``.

    Raises:
        OrbitFileError: One line naming the file and the field at fault (missing file,
            malformed field, or an orbit made for another build of the model).
    """
    source = Path(path) if path is not None else orbit_path(model)
    where = str(source)
    fields = file_fields(read_json(source, OrbitFileError), where, (ORBIT_FORMAT,),
                         OrbitFileError, "orbit")  # fmt: skip
    record = read_record(OrbitRecord, fields, where, error=OrbitFileError)
    return record.orbit(model, where)
