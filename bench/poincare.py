"""Benchmark of Theorem 1's Jacobians and their sensitivities for biped3d; prints JSON.

Setting (as tests/test_linearization.py): the stored orbit with its initial controller
(xi_0: H = B^T selecting the actuated joints, section 6.3), the 15 IMU angles of
``synth.control.observer.IMU_BODIES`` and a left/right-symmetric high-gain observer
(``BANDWIDTH``, eps = 1) built through ``observer_parameter_maps``: 54 controller and 271
observer parameters.

Ours (``synth.analysis.linearization`` + ``synth.analysis.sensitivity``), for each
collocation tolerance of ``--tols``: seconds of ``prepare`` (nominal orbit, tables, mesh selection;
once per orbit), of A11, A22, the full A (36 x 36), all dA11/dxi and all dA22/deta (median of
``--repeat`` calls), the steps per domain, and the relative error max |X - X_ref| /
max |X_ref| of A11, A22 and A against the CVODES route at 1e-12
(``synth.analysis.reference.output_feedback_jacobian``, also timed), and of the sensitivities
against ours at the tightest tolerance.

Finite differences of the nonlinear, event-located map (the way a user would do it
without this library: ``synth.sim.hybrid.simulate``, scipy ``solve_ivp`` DOP853 at
``SIM_TOL`` on the compiled closed loop, central step ``FD_EPS``):

- A11: 2 n_x = 36 strides of the plant; A: 72 strides of plant + observer in (x, x_hat),
  transformed to (x, e); A22 alone: 36 strides perturbing e at x = x*;
- dA11/dxi_k and dA22/deta_k: central differences (step ``PARAMETER_STEP``, relative for
  eta) of those FD Jacobians for ``--fd-parameters`` seeded parameters; the seconds for
  all 54 and 271 are that per-parameter time times the count (labelled
  ``extrapolated``: the full run would take hours).

Kernels (keys ``"A"`` and ``"sensitivities"``, at ``KERNEL_TOL``): the default kernel
(``synth.analysis.kernels.CompiledKernel``: A and the observer block in C, the rest the
batched numpy kernel) against the reference kernel (``lin.with_kernel(ReferenceKernel())``)
on the same tables, timed side by side (the two interleaved in each of
``--kernel-repeat`` rounds, medians); the accuracy of each: A against the CVODES route
at 1e-12, all dA11/dxi and dA22/deta against ours at the tightest of ``--tols`` and
against each other.

Ratios are FD seconds over ours at each tolerance, timed in the same run. The machine is
shared: rerun for spread. Run as a module (bench/modelgen.py would shadow the package):
python -m bench.poincare [--tols 1e-6 1e-8] [--skip-fd] > poincare.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from bench import run
from synth.analysis.kernels import ReferenceKernel
from synth.analysis.linearization import OrbitLinearization
from synth.analysis.reference import output_feedback_jacobian
from synth.analysis.sensitivity import (
    controller_parameter_maps,
    controller_sensitivity,
    observer_gains,
    observer_parameter_maps,
    observer_sensitivity,
)
from synth.control.observer import (
    IMU_BODIES,
    MeasurementModel,
    Observer,
    ObserverGains,
    high_gain_observer,
)
from synth.gaits.orbit import load_orbit
from synth.sim.poincare_map import fd_jacobian, poincare_map

MODEL = "biped3d"
#: Central step of the FD Jacobians (rad, rad/s): the best one of tests/test_linearization.
FD_EPS = 1e-6
#: solve_ivp tolerance of the FD route (rtol = atol).
SIM_TOL = 1e-12
#: Central step of the FD sensitivities (relative for eta).
PARAMETER_STEP = 1e-3
#: Observer bandwidth, rad/s: at 20 the initial observer is stable with A22 of order 1
#: (rho ~ 0.013); at 40 (the tests') A22 ~ 1e-11 is below the FD route's noise, and
#: below 20 this high-gain seed is unstable (rho 2.3 at 15).
BANDWIDTH = 20.0
#: CVODES tolerance of the reference A.
REFERENCE_TOL = 1e-12
SEED = 5
#: Collocation tolerance of the kernel comparison (keys "A" and "sensitivities").
KERNEL_TOL = 1e-6


def _complex(values: np.ndarray) -> list[list[float]]:
    return [[float(v.real), float(v.imag)] for v in values]


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a - ref)) / np.max(np.abs(ref)))


def _log(msg: str) -> None:
    print(f"bench/poincare: {msg}", file=sys.stderr, flush=True)


def _timed(fn: Callable[[], Any], repeat: int = 1) -> tuple[Any, float]:
    """``(last result, median seconds)`` of ``repeat`` calls."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


class Setting:
    """The orbit, controller, measurement, symmetric observer and parameter maps."""

    def __init__(self) -> None:
        self.model = importlib.import_module(f"generated.{MODEL}").model
        self.orbit = load_orbit(self.model)
        self.measurement = MeasurementModel(IMU_BODIES)
        seed = high_gain_observer(
            self.orbit.controller, self.measurement, self.orbit.x0[: self.model.n_q], BANDWIDTH
        )
        self.ctl_maps = controller_parameter_maps(self.model, self.orbit.domain)
        self.obs_maps = observer_parameter_maps(self.model, self.measurement, self.orbit.domain)
        self.eta = np.linalg.lstsq(
            self.obs_maps[self.orbit.domain], seed.gains.eta(self.orbit.domain), rcond=None
        )[0]
        self.reference_gains = self.gains(self.eta)

    def gains(self, eta: np.ndarray) -> ObserverGains:
        return observer_gains(eta, self.obs_maps, self.model.n_x, self.measurement.size)

    def controller(self, theta: np.ndarray) -> Any:
        xi = {d: Pi @ theta for d, Pi in self.ctl_maps.items()}
        return self.orbit.controller.with_parameters(xi=xi)

    def observer(self, eta: np.ndarray) -> Observer:
        return Observer(self.orbit.controller, self.measurement, self.gains(eta))

    def prepare(self, tol: float) -> OrbitLinearization:
        return OrbitLinearization.from_orbit(
            self.orbit, measurement=self.measurement, gains=self.reference_gains, tol=tol
        )


# ---------------------------------------------------------------- ours
def ours(s: Setting, tol: float, repeat: int, ref: Any) -> tuple[dict, dict]:
    """Timings and errors of the collocation route at ``tol``; also the sensitivities."""
    lin, t_prep = _timed(lambda: s.prepare(tol))
    gains = s.reference_gains
    a11, t11 = _timed(lambda: lin.state_jacobian(), repeat)
    err, t22 = _timed(lambda: lin.error_jacobian(gains), repeat)
    a22, eig22 = err.A22, err.eigenvalues
    aug, ta = _timed(lambda: lin.augmented_jacobian(gains), repeat)
    d11, td11 = _timed(lambda: controller_sensitivity(lin, maps=s.ctl_maps), repeat)
    d22, td22 = _timed(lambda: observer_sensitivity(lin, gains, s.obs_maps), repeat)
    row = {
        "tol": tol,
        "steps_per_domain": [t.steps for t in lin.tables],
        "seconds_prepare": t_prep,
        "seconds_A11": t11,
        "seconds_A22": t22,
        "seconds_A": ta,
        "seconds_all_dA11_dxi": td11,
        "seconds_all_dA22_deta": td22,
        "n_xi": int(d11.derivatives.shape[0]),
        "n_eta": int(d22.derivatives.shape[0]),
        "relative_error_A11_vs_cvodes": _rel(a11.A11, ref.A11),
        "relative_error_A22_vs_cvodes": _rel(a22, ref.A22),
        "relative_error_A_vs_cvodes": _rel(aug.A, ref.A),
        "spectral_radius_A11": a11.spectral_radius,
        "eigenvalues_A11": _complex(a11.eigenvalues[:6]),
        "spectral_radius_A22": err.spectral_radius,
        "eigenvalues_A22": _complex(eig22[:6]),
    }
    return row, {"lin": lin, "A11": a11.A11, "A": aug.A, "d11": d11, "d22": d22, "tol": tol}


# ---------------------------------------------------------------- kernels
def kernels(s: Setting, repeat: int, ref: Any, tightest: dict) -> tuple[dict, dict]:
    """Reference vs default kernel at ``KERNEL_TOL``, interleaved; ``("A", "sensitivities")``."""
    lin = s.prepare(KERNEL_TOL)
    by_kernel = {True: lin.with_kernel(ReferenceKernel()), False: lin}
    gains = s.reference_gains

    def A(reference: bool) -> np.ndarray:
        return by_kernel[reference].augmented_jacobian(gains).A

    def sensitivities(reference: bool) -> tuple[np.ndarray, np.ndarray]:
        d11 = controller_sensitivity(by_kernel[reference], maps=s.ctl_maps)
        d22 = observer_sensitivity(by_kernel[reference], gains, s.obs_maps)
        return d11.derivatives, d22.derivatives

    times: dict[str, dict[bool, list[float]]] = {"A": {}, "sensitivities": {}}
    values: dict[str, dict[bool, Any]] = {"A": {}, "sensitivities": {}}
    for _ in range(repeat):
        for key, fn in (("A", A), ("sensitivities", sensitivities)):
            for reference in (True, False):
                t0 = time.perf_counter()
                values[key][reference] = fn(reference)
                times[key].setdefault(reference, []).append(time.perf_counter() - t0)
    med = {k: {r: statistics.median(v) for r, v in t.items()} for k, t in times.items()}
    steps = [t.steps for t in lin.tables]

    def timing(key: str) -> dict:
        return {
            "tol": KERNEL_TOL,
            "new_kernel": repr(lin.kernel),
            "steps_per_domain": steps,
            "repeat": repeat,
            "reference_s": med[key][True],
            "new_s": med[key][False],
            "speedup": med[key][True] / med[key][False],
            "reference_all_s": times[key][True],
            "new_all_s": times[key][False],
        }

    a = timing("A")
    a["reference_error"] = _rel(values["A"][True], ref.A)
    a["new_error"] = _rel(values["A"][False], ref.A)
    a["new_vs_reference"] = _rel(values["A"][False], values["A"][True])
    sens = timing("sensitivities")
    t11, t22 = tightest["d11"].derivatives, tightest["d22"].derivatives
    for label, r in (("reference", True), ("new", False)):
        d11, d22 = values["sensitivities"][r]
        sens[f"{label}_error_dA11_vs_tightest"] = _rel(d11, t11)
        sens[f"{label}_error_dA22_vs_tightest"] = _rel(d22, t22)
    (n11, n22), (o11, o22) = values["sensitivities"][False], values["sensitivities"][True]
    sens["new_vs_reference_dA11"] = _rel(n11, o11)
    sens["new_vs_reference_dA22"] = _rel(n22, o22)
    sens["tightest_tol"] = tightest["tol"]
    return a, sens


# ---------------------------------------------------------------- finite differences
def fd_A11(s: Setting, theta: np.ndarray, lin: OrbitLinearization) -> np.ndarray:
    ctl = s.controller(theta)
    P = fd_jacobian(s.model, ctl, s.orbit.domain, s.orbit.x0, FD_EPS, rtol=SIM_TOL, atol=SIM_TOL)
    return lin.reduce(P)


def fd_A(s: Setting, eta: np.ndarray) -> np.ndarray:
    """A in (x, e) from 72 strides of (x, x_hat)."""
    n = s.model.n_x
    x_aug = np.concatenate([s.orbit.x0, s.orbit.x0])
    obs = s.observer(eta)
    J = fd_jacobian(s.model, obs, s.orbit.domain, x_aug, FD_EPS, rtol=SIM_TOL, atol=SIM_TOL)
    T = np.block([[np.eye(n), np.zeros((n, n))], [np.eye(n), -np.eye(n)]])
    return T @ J @ np.linalg.inv(T)


def fd_A22(s: Setting, eta: np.ndarray) -> np.ndarray:
    """A22 from 36 strides: e = x - x_hat perturbed at x = x*."""
    obs = s.observer(eta)
    n = s.model.n_x
    x = s.orbit.x0

    def stride(x_hat: np.ndarray) -> np.ndarray:
        xa = np.concatenate([x, x_hat])
        return poincare_map(s.model, obs, s.orbit.domain, xa, rtol=SIM_TOL, atol=SIM_TOL)

    A22 = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = FD_EPS
        plus, minus = stride(x - e), stride(x + e)
        A22[:, j] = ((plus[:n] - plus[n:]) - (minus[:n] - minus[n:])) / (2 * FD_EPS)
    return A22


def finite_differences(s: Setting, tightest: dict, n_params: int) -> dict:
    lin = tightest["lin"]
    theta = tightest["d11"].parameters
    eta = tightest["d22"].parameters
    rng = np.random.default_rng(SEED)
    out: dict = {"eps": FD_EPS, "sim_tol": SIM_TOL, "parameter_step": PARAMETER_STEP}

    _log("FD A11 (36 strides) ...")
    A11, t11 = _timed(lambda: fd_A11(s, theta, lin))
    _log(f"FD A11 {t11:.1f} s; FD A (72 augmented strides) ...")
    A, ta = _timed(lambda: fd_A(s, eta))
    _log(f"FD A {ta:.1f} s; FD A22 (36 augmented strides) ...")
    A22, t22 = _timed(lambda: fd_A22(s, eta))
    _log(f"FD A22 {t22:.1f} s")
    out.update(
        {
            "seconds_A11": t11,
            "seconds_A": ta,
            "seconds_A22": t22,
            "A11": A11,
            "A": A,
            "A22": A22,
        }
    )

    # sensitivities: xi among the unactuated columns of H0 (the others are gauge, dA11 = 0)
    ks = rng.choice(3 * s.model.n_u, n_params, replace=False)
    t_xi, err_xi = [], []
    for k in ks:
        d = np.zeros_like(theta)
        d[k] = PARAMETER_STEP
        _log(f"FD dA11/dxi_{k} (72 strides) ...")
        fd, t = _timed(
            lambda d=d: (
                (fd_A11(s, theta + d, lin) - fd_A11(s, theta - d, lin)) / (2 * PARAMETER_STEP)
            )
        )
        t_xi.append(t)
        err_xi.append(_rel(fd, tightest["d11"].derivatives[k]))
    ms = rng.choice(eta.size, n_params, replace=False)
    t_eta, err_eta = [], []
    for k in ms:
        step = PARAMETER_STEP * max(1.0, abs(eta[k]))
        d = np.zeros_like(eta)
        d[k] = step
        _log(f"FD dA22/deta_{k} (72 augmented strides) ...")
        fd, t = _timed(
            lambda d=d, step=step: (fd_A22(s, eta + d) - fd_A22(s, eta - d)) / (2 * step)
        )
        t_eta.append(t)
        err_eta.append(_rel(fd, tightest["d22"].derivatives[k]))
    n_xi, n_eta = theta.size, eta.size
    out.update(
        {
            "xi_indices": [int(k) for k in ks],
            "seconds_per_dA11_dxi": statistics.mean(t_xi),
            "seconds_all_dA11_dxi_extrapolated": statistics.mean(t_xi) * n_xi,
            "relative_difference_dA11_dxi_vs_ours": err_xi,
            "eta_indices": [int(k) for k in ms],
            "seconds_per_dA22_deta": statistics.mean(t_eta),
            "seconds_all_dA22_deta_extrapolated": statistics.mean(t_eta) * n_eta,
            "relative_difference_dA22_deta_vs_ours": err_eta,
        }
    )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--tols", type=float, nargs="+", default=[1e-6, 1e-8, 1e-10])
    parser.add_argument("--repeat", type=int, default=5, help="calls per timing (median)")
    parser.add_argument("--fd-parameters", type=int, default=1, help="FD sensitivities timed")
    parser.add_argument("--skip-fd", action="store_true", help="skip the FD route")
    parser.add_argument(
        "--kernel-repeat", type=int, default=15, help="interleaved rounds, reference vs new"
    )
    args = parser.parse_args(argv)
    s = Setting()
    out: dict = {
        "model": MODEL,
        "n_x": s.model.n_x,
        "python": platform.python_version(),
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "observer_bandwidth_rad_s": BANDWIDTH,
    }

    _log("CVODES reference A (interpreted field, first call builds the integrators) ...")
    ref, t_ref = _timed(
        lambda: output_feedback_jacobian(
            s.model,
            s.observer(s.eta),
            s.orbit.domain,
            s.orbit.x0,
            REFERENCE_TOL,
            step_times=s.orbit.step_times,
        )
    )
    out["cvodes_reference"] = {"tol": REFERENCE_TOL, "seconds_A": t_ref}

    rows, results = [], []
    for tol in sorted(args.tols, reverse=True):
        _log(f"ours at tol {tol:g} ...")
        row, result = ours(s, tol, args.repeat, ref)
        rows.append(row)
        results.append(result)
        _log(
            f"  steps {row['steps_per_domain']}, A {1e3 * row['seconds_A']:.0f} ms, "
            f"error {row['relative_error_A_vs_cvodes']:.1e}"
        )
    last = results[-1]
    for row, prev in zip(rows[:-1], results[:-1], strict=True):  # against the tightest tol
        row["relative_error_dA11_vs_tightest"] = _rel(
            prev["d11"].derivatives, last["d11"].derivatives
        )
        row["relative_error_dA22_vs_tightest"] = _rel(
            prev["d22"].derivatives, last["d22"].derivatives
        )
    out["ours"] = rows
    _log(f"reference vs new kernel at tol {KERNEL_TOL:g} ({args.kernel_repeat} rounds) ...")
    out["A"], out["sensitivities"] = kernels(s, args.kernel_repeat, ref, last)
    _log(
        f"  A {1e3 * out['A']['reference_s']:.1f} -> {1e3 * out['A']['new_s']:.1f} ms "
        f"({out['A']['speedup']:.2f}x); sensitivities "
        f"{1e3 * out['sensitivities']['reference_s']:.1f} -> "
        f"{1e3 * out['sensitivities']['new_s']:.1f} ms ({out['sensitivities']['speedup']:.2f}x)"
    )
    tight = rows[-1]
    out["rho_A11"] = tight["spectral_radius_A11"]
    out["rho_A22"] = tight["spectral_radius_A22"]

    if not args.skip_fd:
        fd = finite_differences(s, last, args.fd_parameters)
        out["fd"] = {k: v for k, v in fd.items() if not isinstance(v, np.ndarray)}
        out["fd"]["relative_error_A11_vs_cvodes"] = _rel(fd["A11"], ref.A11)
        out["fd"]["relative_error_A22_vs_cvodes"] = _rel(fd["A22"], ref.A22)
        out["fd"]["relative_error_A_vs_cvodes"] = _rel(fd["A"], ref.A)
        out["relative_difference_fd_vs_ours"] = {  # ours at the tightest tolerance
            "A11": _rel(fd["A11"], last["A11"]),
            "A": _rel(fd["A"], last["A"]),
            "A22": _rel(fd["A22"], last["A"][s.model.n_x :, s.model.n_x :]),
        }
        out["ratios_fd_over_ours"] = [
            {
                "tol": row["tol"],
                "A11": fd["seconds_A11"] / row["seconds_A11"],
                "A22": fd["seconds_A22"] / row["seconds_A22"],
                "A": fd["seconds_A"] / row["seconds_A"],
                "all_dA11_dxi": fd["seconds_all_dA11_dxi_extrapolated"]
                / row["seconds_all_dA11_dxi"],
                "all_dA22_deta": fd["seconds_all_dA22_deta_extrapolated"]
                / row["seconds_all_dA22_deta"],
            }
            for row in rows
        ]
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run(main, "bench.poincare"))
