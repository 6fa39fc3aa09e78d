"""The runtime face of a generated package: numpy functions over the compiled library.

``GeneratedModel`` loads ``model.json`` and the compiled library of a package under
``generated/`` by explicit path (compiling ``model.c`` on first use when the library for
this content hash is missing), and offers documented numpy functions plus the CasADi
functions for automatic differentiation.

Shapes: ``q, dq`` are ``(n_q,)``; ``x = (q, dq)`` is ``(2 n_q,)``; ``u`` is ``(n_u,)``;
``qe = (base position, q)`` is ``(n_qe,)``; ``p = (slope,)`` in rad. Units: rad, m, s,
kg, N, N m. An argument of the wrong size raises :class:`~modelgen.errors.ShapeError`,
an unknown domain :class:`~modelgen.errors.UnknownDomain` (one line each, naming the
model).

A package built anywhere (``modelgen build robot.toml --out DIR``) is loaded by path,
without touching ``sys.path``: ``GeneratedModel(Path("DIR/robot"))``. The runtime needs
NumPy and CasADi only; it never imports the generator (SymPy, Jinja).
"""

from __future__ import annotations

import importlib.util
import json
import sys
import threading
import types
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from modelgen.compiler import compile_library, library_path
from modelgen.errors import ModelgenError, ShapeError, UnknownDomain, UnknownPoint

__all__ = ["FastCall", "GeneratedModel"]

Array = np.ndarray


class FastCall:
    """Numpy calls of a CasADi Function through its buffer API (no DM conversions).

    Converting numpy arrays to and from ``casadi.DM`` costs ~20-40 us a call, far more
    than evaluating a compiled model (~1 us). The buffer API lets the function read and
    write preallocated numpy arrays instead. A call (``__call__``) is atomic: threads may
    share an instance (the model's own functions are shared); ``set`` + ``run`` sequences
    are not, so an instance used that way belongs to one thread.

    Args:
        function: A CasADi function with dense inputs and outputs.
        label: Prefix of error messages (e.g. the model's name).

    Raises:
        ShapeError: (from calls) an argument whose size is not the input's size; the
            message names the function, the argument and the expected shape.
    """

    def __init__(self, function: ca.Function, label: str | None = None) -> None:
        self.function = function
        self._lock = threading.Lock()
        self._label = f"{label}: {function.name()}" if label else function.name()
        self._dense = all(
            function.sparsity_in(i).is_dense() for i in range(function.n_in())
        ) and all(function.sparsity_out(i).is_dense() for i in range(function.n_out()))
        self._in = [np.zeros(function.numel_in(i)) for i in range(function.n_in())]
        self._out = [np.zeros(function.numel_out(i)) for i in range(function.n_out())]
        self._shapes = [function.size_out(i) for i in range(function.n_out())]
        if self._dense:
            self._buffer, self._trigger = function.buffer()
            for i, a in enumerate(self._in):
                self._buffer.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
            for i, a in enumerate(self._out):
                self._buffer.set_res(i, memoryview(a))  # type: ignore[call-arg, arg-type]

    def __call__(self, *args: Any) -> list[Array]:
        """Evaluate; inputs are array-likes of the input sizes, outputs fresh arrays."""
        if len(args) != len(self._in):
            raise ShapeError(
                f"{self._label}: takes {len(self._in)} arguments "
                f"({', '.join(self.function.name_in())}), got {len(args)}"
            )
        if not self._dense:
            for i, value in enumerate(args):
                if np.size(value) != self._in[i].size:
                    raise self._shape_error(i, value)
            out = self.function.call([np.asarray(a, dtype=float) for a in args])
            return [np.asarray(o.full()) for o in out]
        with self._lock:
            for i, value in enumerate(args):
                self.set(i, value)
            return self.run()

    def set(self, i: int, value: Any) -> None:
        """Write input ``i``; it stays set for later ``run`` calls."""
        flat = np.ravel(value, order="F")
        target = self._in[i]
        if flat.size != target.size:
            raise self._shape_error(i, value)
        target[:] = flat

    def _shape_error(self, i: int, value: Any) -> ShapeError:
        rows, cols = self.function.size_in(i)
        shape = f"({rows},)" if cols == 1 else f"({rows}, {cols})"
        return ShapeError(
            f"{self._label}: argument {self.function.name_in(i)!r} must have shape {shape}, "
            f"got shape {np.shape(value)}"
        )

    def run(self, outputs: tuple[int, ...] | None = None) -> list[Array]:
        """Evaluate with the inputs as set; return copies of ``outputs`` (default all)."""
        if not self._dense:
            out = self.function.call([a.copy() for a in self._in])
            return [np.asarray(out[i].full()) for i in (outputs or range(len(out)))]
        self._trigger()
        chosen = range(len(self._out)) if outputs is None else outputs
        return [self._out[i].reshape(self._shapes[i], order="F").copy() for i in chosen]


class GeneratedModel:
    """A compiled hybrid model: per-domain pinned dynamics, impacts, guards, kinematics.

    Args:
        package_dir: The generated package folder (holding ``model.json``, ``model.c``,
            ``_casadi.py``).
    """

    def __init__(self, package_dir: Path) -> None:
        self.package_dir = Path(package_dir).absolute()
        meta_path = self.package_dir / "model.json"
        try:
            self.meta: dict[str, Any] = json.loads(meta_path.read_text())
        except OSError as exc:
            raise ModelgenError(
                f"{meta_path}: cannot read a generated model ({exc.strerror}; "
                "build it with: modelgen build SPEC --out DIR)"
            ) from None
        self.name: str = self.meta["name"]
        self.n_q: int = self.meta["n_q"]
        self.n_x: int = 2 * self.n_q
        self.n_u: int = self.meta["n_u"]
        self.n_qe: int = self.meta["n_qe"]
        self.n_t: int = len(self.meta["translation_axes"])
        self.coordinates: tuple[str, ...] = tuple(self.meta["coordinates"])
        self.actuated: tuple[str, ...] = tuple(self.meta["actuated"])
        self.points_names: tuple[str, ...] = tuple(self.meta["points"])
        self.bodies: tuple[str, ...] = tuple(self.meta["bodies"])
        self.domains: tuple[str, ...] = tuple(d["name"] for d in self.meta["domains"])
        self.B: Array = np.array(self.meta["B"], dtype=float).reshape(self.n_q, self.n_u)
        self.total_mass: float = float(self.meta["total_mass"])
        self.default_p: Array = np.array([self.meta["slope"]], dtype=float)
        self.symmetry: Array | None = (
            np.array(self.meta["symmetry"], dtype=float) if self.meta["symmetry"] else None
        )
        self._domain = {d["name"]: d for d in self.meta["domains"]}
        self.relabel: dict[str, Array] = {
            d["name"]: np.array(d["relabel"], dtype=float) for d in self.meta["domains"]
        }
        self._ext: dict[str, FastCall] = {}

    # ------------------------------------------------------------------ loading
    @property
    def library(self) -> Path:
        """The compiled library for this package's content hash, in its build folder.

        The build folder is :func:`modelgen.locations.build_dir`: ``_build`` in the
        package, or the user cache for an installed package.
        """
        return library_path(self.package_dir, self.name, self.meta["hash"])

    def external(self, fname: str) -> ca.Function:
        """The compiled function ``fname`` loaded from the package's library."""
        lib = self.library
        if not lib.exists():
            print(f"modelgen: compiling {self.name} library (first use)", file=sys.stderr)
            compile_library(self.package_dir / "model.c", lib)
        return ca.external(fname, str(lib))

    @cached_property
    def casadi(self) -> Mapping[str, ca.Function]:
        """The symbolic CasADi SX functions, by name (for AD and further codegen)."""
        module = _load_module(self.package_dir / "_casadi.py", f"_hzd_generated_{self.name}_casadi")
        functions: dict[str, ca.Function] = module.build()
        return functions

    def _call(self, fname: str, *args: Any) -> list[Array]:
        f = self._ext.get(fname)
        if f is None:
            f = FastCall(self.external(fname), self.name)
            self._ext[fname] = f
        return f(*args)

    def _p(self, p: Any) -> Array:
        return self.default_p if p is None else np.atleast_1d(np.asarray(p, dtype=float))

    def _check_domain(self, domain: str) -> None:
        if domain not in self._domain:
            raise UnknownDomain(self.name, domain, self.domains)

    def _split(self, x: Any) -> tuple[Array, Array]:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_x,):
            raise ShapeError(
                f"{self.name}: argument 'x' must have shape ({self.n_x},), got shape {x.shape}"
            )
        return x[: self.n_q], x[self.n_q :]

    def _vector(self, name: str, value: Any, n: int) -> Array:
        v = np.asarray(value, dtype=float)
        if v.shape != (n,):
            raise ShapeError(
                f"{self.name}: argument {name!r} must have shape ({n},), got shape {v.shape}"
            )
        return v

    # ------------------------------------------------------------------ pinned model
    def M(self, domain: str, q: Any) -> Array:
        """Mass matrix of the pinned model of ``domain``, ``(n_q, n_q)``, kg m^2."""
        self._check_domain(domain)
        return self._call(f"M_{domain}", q)[0]

    def h(self, domain: str, q: Any, dq: Any, p: Any = None) -> Array:
        """Coriolis, centrifugal and gravity terms ``C(q,dq) dq + G(q)``, ``(n_q,)``."""
        self._check_domain(domain)
        return self._call(f"h_{domain}", q, dq, self._p(p))[0].ravel()

    def ddq(self, domain: str, q: Any, dq: Any, u: Any, p: Any = None) -> Array:
        """Joint accelerations solving ``M ddq + h = B u`` (a linear solve), ``(n_q,)``."""
        u = np.zeros(self.n_u) if u is None else self._vector("u", u, self.n_u)
        rhs = self.B @ u - self.h(domain, q, dq, p)
        return np.linalg.solve(self.M(domain, q), rhs)

    def dynamics(self, domain: str, x: Any, u: Any = None, p: Any = None) -> Array:
        """State derivative ``f(x) + g(x) u``, ``(n_x,)``."""
        self._check_domain(domain)
        q, dq = self._split(x)
        return np.concatenate([dq, self.ddq(domain, q, dq, u, p)])

    def f(self, domain: str, x: Any, p: Any = None) -> Array:
        """Drift vector field ``f(x) = (dq, -M^-1 h)``, ``(n_x,)``."""
        return self.dynamics(domain, x, None, p)

    def g(self, domain: str, x: Any) -> Array:
        """Input matrix ``g(x) = (0, M^-1 B)``, ``(n_x, n_u)``."""
        self._check_domain(domain)
        q, _ = self._split(x)
        lower = np.linalg.solve(self.M(domain, q), self.B) if self.n_u else self.B
        return np.vstack([np.zeros((self.n_q, self.n_u)), lower])

    def points(self, domain: str, q: Any) -> dict[str, Array]:
        """World positions of the named points with the stance foot at the origin, m."""
        self._check_domain(domain)
        out = self._call(f"points_{domain}", q)
        return {n: o.ravel() for n, o in zip(self.points_names, out, strict=True)}

    def J_swing(self, domain: str, q: Any) -> Array:
        """Jacobian of the swing-foot position w.r.t. q (stance pinned), ``(3, n_q)``."""
        self._check_domain(domain)
        return self._call(f"J_swing_{domain}", q)[0]

    def guard(self, domain: str, x: Any) -> tuple[float, float]:
        """``(s, sigma)``: swing-foot height (m) and its rate (m/s); impact at s = 0, sigma < 0."""
        self._check_domain(domain)
        q, dq = self._split(x)
        s, sigma = self._call(f"guard_{domain}", q, dq)
        return float(s[0, 0]), float(sigma[0, 0])

    def guard_gradient(self, domain: str, x: Any) -> Array:
        """Gradient ``ds/dx`` of the guard (1/m units of m per state unit), ``(n_x,)``."""
        q, _ = self._split(x)
        return np.concatenate([self.J_swing(domain, q)[2], np.zeros(self.n_q)])

    def com(self, domain: str, x: Any) -> tuple[Array, Array]:
        """Centre of mass position (m) and velocity (m/s) relative to the stance foot."""
        self._check_domain(domain)
        q, dq = self._split(x)
        pc, vc = self._call(f"com_{domain}", q, dq)
        return pc.ravel(), vc.ravel()

    def energy(self, domain: str, x: Any, p: Any = None) -> tuple[float, float]:
        """Kinetic and potential energy (J); potential is zero at the stance-foot height."""
        self._check_domain(domain)
        q, dq = self._split(x)
        T, V = self._call(f"energy_{domain}", q, dq, self._p(p))
        return float(T[0, 0]), float(V[0, 0])

    def grf(self, domain: str, x: Any, u: Any = None, p: Any = None) -> Array:
        """Ground reaction force on the stance foot (N, world axes), ``(3,)``."""
        self._check_domain(domain)
        q, dq = self._split(x)
        acc = self.ddq(domain, q, dq, u, p)
        return self._call(f"grf_{domain}", q, dq, acc, self._p(p))[0].ravel()

    def phase(self, domain: str, q: Any) -> float:
        """Phasing variable: virtual stance-leg angle from the horizontal, sagittal plane (rad)."""
        self._check_domain(domain)
        return float(self._call(f"phase_{domain}", q)[0][0, 0])

    def phase_terms(self, domain: str, x: Any) -> tuple[float, Array, float]:
        """``(tau, dtau/dq (n_q,), d2tau/dt2 at ddq = 0)`` of the phasing variable (rad, s)."""
        self._check_domain(domain)
        q, dq = self._split(x)
        tau, dtau, bias = self._call(f"phase_terms_{domain}", q, dq)
        return float(tau[0, 0]), dtau.ravel(), float(bias[0, 0])

    # ------------------------------------------------------------------ extended model
    def M_e(self, q: Any) -> Array:
        """Mass matrix of the floating model in ``qe = (base position, q)``, ``(n_qe, n_qe)``."""
        return self._call("M_e", q)[0]

    def h_e(self, q: Any, dqe: Any, p: Any = None) -> Array:
        """Bias forces of the floating model, ``(n_qe,)``."""
        return self._call("h_e", q, dqe, self._p(p))[0].ravel()

    def J_e(self, point: str, q: Any) -> Array:
        """Jacobian of a contact point's position w.r.t. ``qe``, ``(n_t, n_qe)``."""
        if point not in self.meta["contacts"]:
            raise UnknownPoint(self.name, point, self.meta["contacts"])
        return self._call(f"J_{point}_e", q)[0]

    def points_e(self, qe: Any) -> dict[str, Array]:
        """World positions of the named points of the floating model, m."""
        out = self._call("points_e", qe)
        return {n: o.ravel() for n, o in zip(self.points_names, out, strict=True)}

    def body_rotations(self, q: Any) -> dict[str, Array]:
        """Rotation matrix (body to world) of every body, ``(3, 3)`` each."""
        out = self._call("body_rotations", q)
        return dict(zip(self.bodies, out, strict=True))

    def body_euler(self, q: Any) -> dict[str, Array]:
        """(yaw, roll, pitch) of every body, ``R = Rz(yaw) Ry(roll) Rx(pitch)``, rad."""
        out = self._call("body_euler", q)
        return {n: o.ravel() for n, o in zip(self.bodies, out, strict=True)}

    def base_velocity(self, domain: str, q: Any, dq: Any) -> Array:
        """Base velocity that keeps the stance foot of ``domain`` at rest, ``(n_t,)`` m/s."""
        self._check_domain(domain)
        stance = self._domain[domain]["stance"]
        J = self.J_e(stance, q)
        return -J[:, self.n_t :] @ self._vector("dq", dq, self.n_q)

    # ------------------------------------------------------------------ impacts
    def impact(self, domain: str, x: Any) -> tuple[Array, Array]:
        """Rigid impact of the swing foot of ``domain`` (the reset map Delta).

        Solves ``[[M_e, -J^T], [J, 0]] [dqe+; F] = [M_e dqe-; 0]`` with ``J`` the swing-foot
        Jacobian of the floating model, then applies the domain's relabelling so that the
        result is in the coordinates of the next domain.

        Returns:
            ``(x_plus, impulse)``: the post-impact state ``(n_x,)`` and the impulse on the
            new stance foot (N s, world axes of the translation), ``(n_t,)``.
        """
        self._check_domain(domain)
        q, dq = self._split(x)
        d = self._domain[domain]
        dqe = np.concatenate([self.base_velocity(domain, q, dq), dq])
        Me = self.M_e(q)
        J = self.J_e(d["swing"], q)
        nt, ne = self.n_t, self.n_qe
        kkt = np.zeros((ne + nt, ne + nt))
        kkt[:ne, :ne] = Me
        kkt[:ne, ne:] = -J.T
        kkt[ne:, :ne] = J
        sol = np.linalg.solve(kkt, np.concatenate([Me @ dqe, np.zeros(nt)]))
        R = self.relabel[domain]
        return np.concatenate([R @ q, R @ sol[nt:ne]]), sol[ne:]

    def next_domain(self, domain: str) -> str:
        """The domain that follows ``domain`` after its impact."""
        self._check_domain(domain)
        return str(self._domain[domain]["next"])

    # ------------------------------------------------------------------ CasADi (AD)
    def dynamics_function(self, domain: str) -> ca.Function:
        """CasADi ``F(x, u, p) -> dx`` of the pinned dynamics (MX, linear solve, AD-ready)."""
        self._check_domain(domain)
        F = self.casadi
        x = ca.MX.sym("x", self.n_x)
        u = ca.MX.sym("u", self.n_u)
        p = ca.MX.sym("p", 1)
        q, dq = x[: self.n_q], x[self.n_q :]
        rhs = ca.mtimes(ca.DM(self.B), u) - F[f"h_{domain}"](q, dq, p)
        acc = ca.solve(F[f"M_{domain}"](q), rhs)
        return ca.Function(
            f"dynamics_{domain}", [x, u, p], [ca.vertcat(dq, acc)], ["x", "u", "p"], ["dx"]
        )

    def impact_function(self, domain: str) -> ca.Function:
        """CasADi ``Delta(x) -> (x_plus, impulse)`` of the impact of ``domain`` (MX)."""
        self._check_domain(domain)
        F = self.casadi
        d = self._domain[domain]
        x = ca.MX.sym("x", self.n_x)
        q, dq = x[: self.n_q], x[self.n_q :]
        nt, ne = self.n_t, self.n_qe
        Jst = F[f"J_{d['stance']}_e"](q)
        dqe = ca.vertcat(-ca.mtimes(Jst[:, nt:], dq), dq)
        Me = F["M_e"](q)
        J = F[f"J_{d['swing']}_e"](q)
        kkt = ca.blockcat([[Me, -J.T], [J, ca.MX(nt, nt)]])
        sol = ca.solve(kkt, ca.vertcat(ca.mtimes(Me, dqe), ca.MX(nt, 1)))
        R = ca.DM(self.relabel[domain])
        x_plus = ca.vertcat(ca.mtimes(R, q), ca.mtimes(R, sol[nt:ne]))
        return ca.Function(
            f"impact_{domain}", [x], [x_plus, sol[ne:]], ["x"], ["x_plus", "impulse"]
        )


def _load_module(path: Path, module_name: str) -> types.ModuleType:
    """Import a Python file by explicit path (no ``sys.path`` changes)."""
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise ModelgenError(f"{path}: cannot load as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module
