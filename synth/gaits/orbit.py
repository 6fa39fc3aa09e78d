"""The closed-loop periodic orbit as a value and as a file.

:class:`ClosedLoopOrbit` is the one orbit type: the virtual-constraint controller whose
q*(tau) was re-interpolated from the orbit (so that the orbit holds for every output
matrix xi, paper Assumption 4), the post-impact state ``x0`` of the first domain, the
step time, and the errors measured when it was computed. It is computed by
:func:`synth.gaits.closed_loop.closed_loop_orbit`; :func:`save_orbit` writes every field
to ``orbit.json`` beside the model and :func:`load_orbit` reads it back, rebuilding the
controller from the stored q*(tau) and gains. An orbit file records the gait it was
computed from (``gait_hash``) and the model build (``model_hash``); a stale one is refused
with :class:`OrbitFileError` naming the command that refreshes it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.virtual_constraints import PhaseCurve, VirtualConstraintController
from synth.cycle import curves_for_cycle, domain_cycle, xi_for_cycle
from synth.gaits.gait import Gait, gait_path
from synth.gaits.phase import PhaseFit
from synth.persistence import DataFileError, read_json, write_json
from synth.sim.hybrid import simulate

__all__ = [
    "DEFAULT_DEGREE",
    "ClosedLoopOrbit",
    "ORBIT_FILE",
    "OrbitFileError",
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
        """The JSON object of the orbit file (plain lists and floats)."""
        model = self.controller.model
        curve = self.fit.curve
        return {
            "format": 1,
            "model": model.name,
            "model_hash": model.meta["hash"],
            "gait_hash": self.gait_hash,
            "domain": self.domain,
            "x0": [float(v) for v in self.x0],
            "step_time": float(self.step_time),
            "tau_start": float(curve.tau_start),
            "tau_end": float(curve.tau_end),
            "degree": curve.degree,
            "coefficients": [[float(c) for c in row] for row in curve.coefficients],
            "gains": [float(g) for g in self.controller.gains],
            "fit_max_error": float(self.fit.max_error),
            "fit_max_velocity_error": float(self.fit.max_velocity_error),
            "min_phase_rate": float(self.fit.min_phase_rate),
            "newton_residuals": [float(r) for r in self.newton_residuals],
            "periodicity_error": float(self.periodicity_error),
            "invariance_error": float(self.invariance_error),
            "decoupling_rcond": float(self.decoupling_rcond),
        }


#: File name of a stored closed-loop orbit beside its generated model.
ORBIT_FILE = "orbit.json"


def orbit_path(model: GeneratedModel) -> Path:
    """Where the orbit of a generated model lives: ``<package_dir>/orbit.json``."""
    return Path(model.package_dir) / ORBIT_FILE


def save_orbit(orbit: ClosedLoopOrbit, path: Path | None = None) -> Path:
    """Write ``orbit`` as JSON (default :func:`orbit_path`); returns the path.

    The file is written atomically (a temporary file beside it, then ``os.replace``).
    """
    target = Path(path) if path is not None else orbit_path(orbit.controller.model)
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
    record = read_json(source, OrbitFileError)
    if not isinstance(record, dict):
        raise OrbitFileError(where, "top level", "must be a JSON object")
    key = "top level"
    try:
        key = "model_hash"
        if record[key] != model.meta["hash"]:
            raise OrbitFileError(
                where, key, f"made for another build of {model.name}", refresh="orbit"
            )
        key = "gait_hash"
        gait_hash = record[key]
        if not isinstance(gait_hash, str) or len(gait_hash) != 64:
            raise OrbitFileError(where, key, "must be the gait's 64-digit hash", refresh="orbit")
        gait_file = gait_path(model)
        if gait_file.is_file() and Gait.load(gait_file).fingerprint != gait_hash:
            raise OrbitFileError(
                where, key, f"computed from another gait than {gait_file}", refresh="orbit"
            )
        key = "coefficients"
        coefficients = np.array(record[key], dtype=float)
        if coefficients.ndim != 2 or coefficients.shape[0] != model.n_q:
            raise OrbitFileError(where, key, f"need {model.n_q} rows of equal length")
        key = "tau_start"
        tau_start = float(record[key])
        key = "tau_end"
        curve = PhaseCurve(tau_start, float(record[key]), coefficients)
        key = "domain"
        domain = str(record[key])
        if domain not in model.domains:
            raise OrbitFileError(where, key, f"{domain!r} is not a domain of {model.name}")
        key = "x0"
        x0 = np.array(record[key], dtype=float)
        if x0.shape != (model.n_x,):
            raise OrbitFileError(where, key, f"need {model.n_x} entries")
        key = "gains"
        gains = tuple(float(g) for g in record[key])
        if len(gains) != 2:
            raise OrbitFileError(where, key, "need two gains (k0, k1)")
        values = {}
        for key in (
            "step_time",
            "fit_max_error",
            "fit_max_velocity_error",
            "min_phase_rate",
            "periodicity_error",
            "invariance_error",
            "decoupling_rcond",
        ):
            values[key] = float(record[key])
        key = "newton_residuals"
        residuals = tuple(float(r) for r in record[key])
    except KeyError:
        raise OrbitFileError(where, key, "missing") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, OrbitFileError):
            raise
        raise OrbitFileError(where, key, f"malformed ({exc})") from None
    controller = VirtualConstraintController(
        model=model,
        curves=curves_for_cycle(model, domain, curve),
        xi=xi_for_cycle(model, domain, model.B.T),
        gains=(gains[0], gains[1]),
    )
    fit = PhaseFit(
        curve=curve,
        max_error=values["fit_max_error"],
        max_velocity_error=values["fit_max_velocity_error"],
        min_phase_rate=values["min_phase_rate"],
    )
    return ClosedLoopOrbit(
        controller=controller,
        domain=domain,
        x0=x0,
        step_time=values["step_time"],
        fit=fit,
        newton_residuals=residuals,
        periodicity_error=values["periodicity_error"],
        invariance_error=values["invariance_error"],
        decoupling_rcond=values["decoupling_rcond"],
        gait_hash=gait_hash,
    )
