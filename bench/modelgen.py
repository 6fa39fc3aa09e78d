"""Benchmark of modelgen: build times, op counts, native M + h timing against Pinocchio.

Run from the repository root::

    python -m bench.modelgen > bench.json          # progress on stderr
    python -m bench.modelgen --models fivelink --states 20000

Prints one JSON document on stdout; see bench/README.md for what each number means. Exit
status 1 when a part could not run or the correctness guard failed (the JSON then lists
the reasons under "problems"), so a partial result is never mistaken for a full one.

Only numpy, casadi, pinocchio and the standard library are used besides modelgen itself;
the two timing loops are small C / C++ programs next to this file, compiled into
bench/_build/ (gitignored) on first use and reused while their source and flags are
unchanged.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench"
BUILD = BENCH / "_build"
MODELS = ("compass", "fivelink", "biped3d")

# Flags of the timing programs. -O3 like the model library (modelgen.compiler.C_FLAGS);
# no -march=native on either side, so neither gets an instruction set the other lacks:
# Pinocchio's algorithms come compiled for any x86-64 in the wheel, and main() builds our
# model libraries portable too (modelgen.compiler.PORTABLE_ENV).
C_FLAGS = ("-O3", "-std=c11", "-Wall", "-Wextra")
CXX_FLAGS = ("-std=c++17", "-O3", "-DNDEBUG")
# The definitions of the wheel's pinocchio_headers target (also in the brief); used when
# the wheel's CMake export cannot be read.
PINOCCHIO_FALLBACK_DEFINES = (
    "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "BOOST_MPL_LIMIT_LIST_SIZE=30",
    "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "BOOST_FUSION_INVOKE_MAX_ARITY=12",
    "PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
    "PINOCCHIO_WITH_URDFDOM",
    "PINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3",
    "PINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0",
    "PINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0",
)
# Above this relative difference the two sides do not compute the same thing and their
# timings must not be compared (agreement is ~1e-15 when the models match).
CHECK_TOLERANCE = 1e-9
# Ground slope p (rad) for every h evaluation, as in the C loops and Pinocchio (whose
# gravity is plain (0, 0, -g)). The numpy wrappers default to the spec's slope, which is
# not 0 for compass, so it is passed explicitly.
SLOPE = 0.0
STAGE_LINE = re.compile(r"^\s+(\S+)\s+(-?\d+(?:\.\d+)?) s$")


def log(message: str) -> None:
    print(f"bench: {message}", file=sys.stderr, flush=True)


def run(cmd: list[str], **kwargs: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, check=False, **kwargs)


def first_line(cmd: list[str]) -> str | None:
    try:
        proc = run(cmd)
    except OSError:
        return None
    lines = (proc.stdout or proc.stderr).strip().splitlines()
    return lines[0] if lines else None


# ---------------------------------------------------------------------------- machine


def machine_info() -> dict[str, Any]:
    cpu = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import pinocchio as pin

    return {
        "nproc": len(os.sched_getaffinity(0)),
        "cpu_count": os.cpu_count(),
        "cpu_model": cpu,
        "loadavg_at_start": list(os.getloadavg()),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "casadi": ca.__version__,
        "pinocchio": pin.__version__,
        "cc": first_line([c_compiler(), "--version"]),
        "cxx": first_line([cxx_compiler(), "--version"]),
    }


def c_compiler() -> str:
    from modelgen.compiler import compiler

    return compiler()


def cxx_compiler() -> str:
    return os.environ.get("CXX") or "g++"


# ---------------------------------------------------------------------------- builds


def modelgen_cmd() -> list[str]:
    exe = shutil.which("modelgen")
    return [exe] if exe else [sys.executable, "-m", "modelgen.cli"]


def time_builds(name: str) -> dict[str, Any]:
    """Wall time of a forced (cold) build and of a cached rebuild into a fresh folder.

    Subprocesses, so the times include interpreter start-up and imports as a user sees
    them. "Cold" means no previous package in the output folder; the OS file cache is
    warm (we do not drop it).
    """
    out = Path(tempfile.mkdtemp(prefix=f"modelgen-bench-{name}-"))
    try:
        cmd = [*modelgen_cmd(), "build", name, "--out", str(out)]
        start = time.perf_counter()
        cold = run([*cmd, "--force"])
        cold_s = time.perf_counter() - start
        if cold.returncode != 0:
            raise RuntimeError(f"modelgen build {name} failed: {cold.stderr.strip()}")
        start = time.perf_counter()
        cached = run(cmd)
        cached_s = time.perf_counter() - start
        if cached.returncode != 0:
            raise RuntimeError(f"modelgen build {name} (cached) failed: {cached.stderr.strip()}")
        stages: dict[str, float] = {}
        for line in cold.stdout.splitlines():
            match = STAGE_LINE.match(line)
            if match:
                # A stage reported twice prints its running total: the last value wins.
                stages[match.group(1)] = float(match.group(2))
        fresh_hash = json.loads((out / name / "model.json").read_text())["hash"]
        return {
            "build_cold_s": round(cold_s, 3),
            "build_cached_s": round(cached_s, 3),
            "build_stages": stages,
            "build_cached_output": cached.stdout.strip().splitlines()[-1:],
            "fresh_build_hash": fresh_hash,
        }
    finally:
        shutil.rmtree(out, ignore_errors=True)


# ---------------------------------------------------------------------------- compiling


def cached_binary(stem: str, source: Path, before: list[str], after: list[str]) -> list[str]:
    """Compile ``source`` unless a binary for this exact source and command exists.

    The command is ``before + [source, -o, binary] + after`` (libraries go after the
    source). The Pinocchio program takes ~1 min to compile, so the binary is keyed by a
    hash of the source text and the command and reused across runs. Returns the command
    with the binary's path last.
    """
    key = hashlib.sha256(source.read_bytes() + "\0".join(before + after).encode()).hexdigest()
    target = BUILD / f"{stem}-{key[:12]}"
    cmd = [*before, str(source), "-o", str(target), *after]
    if target.exists():
        return cmd
    BUILD.mkdir(parents=True, exist_ok=True)
    log(f"compiling {source.name} (once per source/flags change)")
    tmp = target.with_suffix(".tmp")
    proc = run([*before, str(source), "-o", str(tmp), *after])
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {source.name} failed:\n{proc.stderr[-3000:]}")
    os.replace(tmp, target)
    return cmd


def build_timing_ours() -> list[str]:
    return cached_binary("timing_ours", BENCH / "timing_ours.c", [c_compiler(), *C_FLAGS], ["-ldl"])


def cmeel_prefix() -> Path:
    """The ``cmeel.prefix`` folder of the pin wheel (include/, lib/)."""
    import cmeel  # a dependency of the pin wheel, installed beside cmeel.prefix
    import pinocchio

    for parent in Path(pinocchio.__file__).resolve().parents:
        if parent.name == "cmeel.prefix":
            return parent
    prefix = Path(cmeel.__file__).resolve().parent.parent / "cmeel.prefix"
    if prefix.is_dir():
        return prefix
    raise RuntimeError("cannot find the cmeel.prefix folder of the pin wheel")


def wheel_defines(prefix: Path) -> list[str]:
    """Compile definitions of the wheel's pinocchio_headers and pinocchio_parsers targets.

    They must match the wheel's build (the urdfdom headers version, the Boost MPL limits
    that size boost::variant in JointModel); reading them from the wheel's CMake export
    keeps them right when the wheel is updated.
    """
    targets = prefix / "lib" / "cmake" / "pinocchio" / "pinocchioTargets.cmake"
    try:
        text = targets.read_text()
    except OSError:
        return list(PINOCCHIO_FALLBACK_DEFINES)
    defines: list[str] = []
    for target in ("pinocchio_headers", "pinocchio_parsers"):
        match = re.search(
            rf"set_target_properties\(pinocchio::{target} PROPERTIES\s+"
            r'INTERFACE_COMPILE_DEFINITIONS "([^"]*)"',
            text,
        )
        if match is None:
            return list(PINOCCHIO_FALLBACK_DEFINES)
        for d in match.group(1).split(";"):
            if d and "$<" not in d and d not in defines:
                defines.append(d)
    return defines


def pinocchio_toolchain() -> dict[str, Any]:
    """Include and library folders for compiling against the pin wheel; explain gaps."""
    prefix = cmeel_prefix()
    lib = prefix / "lib"
    if not list(lib.glob("libpinocchio_default.so*")):
        raise RuntimeError(f"no libpinocchio_default.so* under {lib}")
    eigen = next(
        (p for p in (prefix / "include" / "eigen3", Path("/usr/include/eigen3")) if p.is_dir()),
        None,
    )
    if eigen is None:
        raise RuntimeError(
            "Eigen headers not found (the pin wheel does not ship them): "
            "apt-get update && apt-get install -y libeigen3-dev"
        )
    urdf_headers = next(
        (
            p
            for p in (
                prefix / "include" / "urdfdom_headers",
                prefix / "include",
                Path("/usr/include"),
            )
            if (p / "urdf_model" / "model.h").exists()
        ),
        None,
    )
    if urdf_headers is None:
        raise RuntimeError(
            "urdfdom headers (urdf_model/model.h) not found: the pin wheel needs them to "
            "compile against pinocchio/parsers/urdf.hpp but does not ship them; "
            "pip install cmeel-urdfdom-headers==3.0.0 (the version the wheel was built with)"
        )
    return {
        "prefix": str(prefix),
        "eigen": str(eigen),
        "urdf_headers": str(urdf_headers),
        "defines": wheel_defines(prefix),
    }


def build_timing_pinocchio(tc: dict[str, Any]) -> list[str]:
    prefix = Path(tc["prefix"])
    lib = prefix / "lib"
    before = [
        cxx_compiler(),
        *CXX_FLAGS,
        f"-I{tc['eigen']}",
        f"-I{prefix / 'include'}",
        f"-I{tc['urdf_headers']}",
        *(f"-D{d}" for d in tc["defines"]),
    ]
    # buildModel lives in libpinocchio_parsers, crba / nonLinearEffects in
    # libpinocchio_default; the rpath finds them (and their $ORIGIN dependencies) at run time.
    after = [f"-L{lib}", "-lpinocchio_parsers", "-lpinocchio_default", f"-Wl,-rpath,{lib}"]
    return cached_binary("timing_pinocchio", BENCH / "timing_pinocchio.cpp", before, after)


# ---------------------------------------------------------------------------- helpers


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| / max |b|: one number per matrix, insensitive to tiny entries."""
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / scale


def best_time(fn: Any, reps: int, *args: Any) -> float:
    """Best wall time of ``fn(*args)`` over ``reps`` calls (least disturbed by others)."""
    best = float("inf")
    for _ in range(reps):
        start = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - start)
    return best


def run_json(cmd: list[str]) -> dict[str, Any]:
    proc = run(cmd)
    if proc.returncode != 0:
        raise RuntimeError(f"{Path(cmd[0]).name} failed: {proc.stderr.strip()}")
    result: dict[str, Any] = json.loads(proc.stdout)
    return result


# ---------------------------------------------------------------------------- per model


class Bench:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.problems: list[str] = []
        self.ours_cmd = build_timing_ours()
        self.ours_bin = self.ours_cmd[self.ours_cmd.index("-o") + 1]
        self.pin_bin: str | None = None
        self.pin_cmd: list[str] | None = None
        self.pin_error: str | None = None
        try:
            tc = pinocchio_toolchain()
            self.pin_cmd = build_timing_pinocchio(tc)
            self.pin_bin = self.pin_cmd[self.pin_cmd.index("-o") + 1]
        except RuntimeError as exc:
            self.pin_error = str(exc)
            self.problems.append(f"pinocchio timing unavailable: {exc}")
            log(f"WARNING: {exc}")

    def model(self, name: str) -> dict[str, Any]:
        from modelgen.build import resolve_spec
        from modelgen.urdf_export import EXTENDED_BASE_JOINTS

        args = self.args
        result: dict[str, Any] = {}
        if not args.skip_build:
            log(f"{name}: timing cold and cached builds")
            result.update(time_builds(name))

        model = importlib.import_module(f"generated.{name}").model
        spec = resolve_spec(name)
        nq, nqe = model.n_q, model.n_qe
        nt = nqe - nq
        domain = model.domains[0]
        # First use compiles the library if it is missing; the C loop needs the file.
        model.M_e(np.zeros(nq))
        lib = str(model.library)
        result["hash"] = model.meta["hash"]
        if "fresh_build_hash" in result and result["fresh_build_hash"] != result["hash"]:
            self.problems.append(
                f"{name}: generated/{name} is stale (hash differs from a fresh build); "
                "timings are of the committed package"
            )
        result.update(n_q=nq, n_qe=nqe, library=lib)
        functions = model.meta["functions"]
        names = ["M_e", "h_e"] + [f"{k}_{d}" for d in model.domains for k in ("M", "h")]
        result["ops"] = {n: functions[n]["ops_after_cse"] for n in names}

        # Seeded states, one stream per model keyed by its name (the same seed and model
        # give the same states on every run and machine, whatever --models lists).
        # Angles and positions U(-1, 1) rad or m, velocities U(-1, 1) rad/s or m/s; the
        # base position only feeds Pinocchio (our M_e, h_e do not depend on it) but is
        # drawn too so that its q is a real state.
        rng = np.random.default_rng([args.seed, zlib.crc32(name.encode())])
        n = args.states
        base = rng.uniform(-1.0, 1.0, (n, nt))
        q = rng.uniform(-1.0, 1.0, (n, nq))
        dqe = rng.uniform(-1.0, 1.0, (n, nqe))
        qe = np.hstack([base, q])
        BUILD.mkdir(parents=True, exist_ok=True)
        ext_file = BUILD / f"{name}_states_ext.bin"
        pinned_file = BUILD / f"{name}_states_pinned.bin"
        np.ascontiguousarray(np.hstack([q, dqe]), dtype="<f8").tofile(ext_file)
        np.ascontiguousarray(np.hstack([q, dqe[:, nt:]]), dtype="<f8").tofile(pinned_file)
        result["states"] = {
            "n": n,
            "seed": [args.seed, zlib.crc32(name.encode())],
            "distribution": "q, base position, dqe ~ U(-1, 1); slope p = 0",
        }

        ours_ext = [self.ours_bin, lib, name, "M_e", "h_e", ext_file, n, args.reps]
        ours_pinned = [self.ours_bin, lib, name, f"M_{domain}", f"h_{domain}", pinned_file]
        ours_pinned += [n, args.reps]

        # Pinocchio on the exported URDF, coordinates permuted by joint name.
        pin_model = None
        perm = None
        pin_run: list[Any] | None = None
        pin_problem = self.pin_error
        urdf = BUILD / f"{name}.urdf"
        export = run([*modelgen_cmd(), "urdf", name, "-o", str(urdf)])
        if export.returncode != 0:
            pin_problem = f"modelgen urdf {name} failed: {export.stderr.strip()}"
            self.problems.append(f"{name}: {pin_problem}")
            log(f"WARNING: {pin_problem}")
        else:
            import pinocchio as pin

            pin_model = pin.buildModelFromUrdf(str(urdf))
            pin_model.gravity.linear = np.array([0.0, 0.0, -spec.gravity])
            ext_names = [*EXTENDED_BASE_JOINTS[spec.dimension], *model.coordinates]
            joints = {pin_model.names[i]: pin_model.joints[i] for i in range(1, pin_model.njoints)}
            if (
                pin_model.nq != nqe
                or pin_model.nv != nqe
                or sorted(joints) != sorted(ext_names)
                or any(j.nq != 1 or j.nv != 1 or j.idx_q != j.idx_v for j in joints.values())
            ):
                raise RuntimeError(f"{name}: the URDF's joints do not match q_e = {ext_names}")
            # perm[k] is Pinocchio's index of our extended coordinate k.
            perm = np.array([joints[nm].idx_q for nm in ext_names])
            q_pin = np.empty_like(qe)
            v_pin = np.empty_like(dqe)
            q_pin[:, perm] = qe
            v_pin[:, perm] = dqe
            pin_file = BUILD / f"{name}_states_pinocchio.bin"
            np.ascontiguousarray(np.hstack([q_pin, v_pin]), dtype="<f8").tofile(pin_file)
            result["pinocchio_coordinate_order"] = [
                pin_model.names[i] for i in range(1, pin_model.njoints)
            ]
            if self.pin_bin is not None:
                pin_run = [self.pin_bin, urdf, pin_file, n, args.reps, repr(spec.gravity)]

        # Native loops, alternated so that both sides see the same machine conditions
        # (frequency scaling, neighbours); the best round of each is kept.
        log(f"{name}: native timing, {args.rounds} rounds x {args.reps} repetitions x {n} states")
        runs: dict[str, list[dict[str, Any]]] = {"ours_ext": [], "ours_pinned": [], "pin": []}
        for _ in range(args.rounds):
            runs["ours_ext"].append(run_json([str(a) for a in ours_ext]))
            if pin_run is not None:
                runs["pin"].append(run_json([str(a) for a in pin_run]))
            runs["ours_pinned"].append(run_json([str(a) for a in ours_pinned]))
        best = {k: min(v, key=lambda r: r["ns_per_pair"]) for k, v in runs.items() if v}
        native: dict[str, Any] = {
            "ours_M_e_h_e_ns": best["ours_ext"]["ns_per_pair"],
            "ours_pinned_M_h_ns": best["ours_pinned"]["ns_per_pair"],
            "pinned_domain": domain,
            "rounds_ours_M_e_h_e_ns": [r["ns_per_pair"] for r in runs["ours_ext"]],
        }
        if "pin" in best:
            native["pinocchio_crba_nle_ns"] = best["pin"]["ns_per_pair"]
            native["rounds_pinocchio_crba_nle_ns"] = [r["ns_per_pair"] for r in runs["pin"]]
        result["native"] = native
        if "pin" in best:
            ratio = best["ours_ext"]["ns_per_pair"] / best["pin"]["ns_per_pair"]
            result["ratio_ours_over_pinocchio"] = round(ratio, 4)
            result["ratio_target_met"] = ratio <= 1.0
        else:
            result["ratio_ours_over_pinocchio"] = None
            result["pinocchio_unavailable"] = pin_problem

        result["casadi_map"] = self.casadi_map(model, q, dqe)
        result["python_per_call_us"] = self.python_calls(model, pin_model, perm, q, dqe, qe)
        diffs = self.check(model, pin_model, perm, q, dqe, qe, best, domain)
        for label in ("external", "sx"):
            diffs[f"casadi_map_{label}_vs_numpy"] = result["casadi_map"][label][
                "max_rel_diff_vs_numpy_first_state"
            ]
        bad = {k: v for k, v in diffs.items() if not v <= CHECK_TOLERANCE}
        result["check"] = {
            "tolerance": CHECK_TOLERANCE,
            "states_compared_python": 3,
            "states_compared_c_loops": 1,
            "pinocchio_compared": pin_model is not None,
            "max_rel_diff": diffs,
            "ok": not bad,
        }
        if bad:
            self.problems.append(f"{name}: correctness guard failed {bad}")
        return result

    # ------------------------------------------------------------------ CasADi map
    def casadi_map(self, model: Any, q: np.ndarray, dqe: np.ndarray) -> dict[str, Any]:
        """Per-state time of ``f.map(N)`` called once from Python on all N states.

        One Python call for N states amortises CasADi's ~19 us call overhead. "external"
        loads the compiled library (what users get); "sx" maps the symbolic function and
        evaluates it in CasADi's SX virtual machine (interpreted, for comparison).
        """
        n = q.shape[0]
        Q = ca.DM(q.T)
        DQE = ca.DM(dqe.T)
        P = ca.DM.zeros(1, n)
        out: dict[str, Any] = {
            "n": n,
            "repetitions": self.args.map_reps,
            "parallelization": "serial",
            # Each call allocates its N outputs (n_qe^2 N doubles for M_e, 11.5 MB for
            # biped3d at N = 10000): at this N that memory traffic, not CasADi's call
            # overhead, dominates the per-state time of the external M_e.
            "note": "includes allocating the N outputs on every call",
        }
        sources = {
            "external": lambda f: ca.external(f, str(model.library)),
            "sx": lambda f: model.casadi[f],
        }
        for label, make in sources.items():
            M_map = make("M_e").map(n)
            h_map = make("h_e").map(n)
            m_s = best_time(M_map, self.args.map_reps, Q) / n
            h_s = best_time(h_map, self.args.map_reps, Q, DQE, P) / n
            # The mapped outputs must be those of the numpy wrappers (first state).
            M0 = np.asarray(M_map(Q))[:, : model.n_qe]
            h0 = np.asarray(h_map(Q, DQE, P))[:, 0]
            out[label] = {
                "M_e_ns_per_state": round(m_s * 1e9, 1),
                "h_e_ns_per_state": round(h_s * 1e9, 1),
                "M_e_h_e_ns_per_state": round((m_s + h_s) * 1e9, 1),
                "max_rel_diff_vs_numpy_first_state": max(
                    rel_diff(M0, model.M_e(q[0])), rel_diff(h0, model.h_e(q[0], dqe[0], SLOPE))
                ),
            }
        return out

    # ------------------------------------------------------------------ Python calls
    def python_calls(
        self,
        model: Any,
        pin_model: Any,
        perm: np.ndarray | None,
        q: np.ndarray,
        dqe: np.ndarray,
        qe: np.ndarray,
    ) -> dict[str, Any]:
        """Microseconds per call from Python, over the first K states, best of reps."""
        k = min(self.args.py_calls, q.shape[0])
        reps = self.args.py_reps
        qs = [np.ascontiguousarray(x) for x in q[:k]]
        ds = [np.ascontiguousarray(x) for x in dqe[:k]]

        def loop_M() -> None:
            for x in qs:
                model.M_e(x)

        def loop_h() -> None:
            for x, v in zip(qs, ds, strict=True):
                model.h_e(x, v, SLOPE)

        out: dict[str, Any] = {
            "calls": k,
            "repetitions": reps,
            "ours_M_e_us": round(best_time(loop_M, reps) / k * 1e6, 3),
            "ours_h_e_us": round(best_time(loop_h, reps) / k * 1e6, 3),
        }
        out["ours_M_e_plus_h_e_us"] = round(out["ours_M_e_us"] + out["ours_h_e_us"], 3)
        if pin_model is not None and perm is not None:
            import pinocchio as pin

            data = pin_model.createData()
            qp = []
            vp = []
            for x, v in zip(qe[:k], dqe[:k], strict=True):
                a = np.empty(x.shape[0])
                b = np.empty(x.shape[0])
                a[perm] = x
                b[perm] = v
                qp.append(a)
                vp.append(b)

            def loop_pin() -> None:
                for x, v in zip(qp, vp, strict=True):
                    pin.crba(pin_model, data, x)
                    pin.nonLinearEffects(pin_model, data, x, v)

            out["pinocchio_crba_plus_nle_us"] = round(best_time(loop_pin, reps) / k * 1e6, 3)
        return out

    # ------------------------------------------------------------------ correctness
    def check(
        self,
        model: Any,
        pin_model: Any,
        perm: np.ndarray | None,
        q: np.ndarray,
        dqe: np.ndarray,
        qe: np.ndarray,
        best: dict[str, dict[str, Any]],
        domain: str,
    ) -> dict[str, float]:
        """Max relative differences showing that the timed computations are the same.

        Python: our numpy M_e, h_e against pin.crba, pin.nonLinearEffects at 3 states.
        C loops: the first state's outputs of each timing program against Python, so the
        programs themselves are checked (inputs read right, same states on both sides).
        """
        nqe, nt = model.n_qe, model.n_qe - model.n_q
        out: dict[str, float] = {}
        ours = best["ours_ext"]
        M_c = np.array(ours["first_M_colmajor"]).reshape(nqe, nqe, order="F")
        h_c = np.array(ours["first_h"])
        out["ours_c_vs_numpy_M_e"] = rel_diff(M_c, model.M_e(q[0]))
        out["ours_c_vs_numpy_h_e"] = rel_diff(h_c, model.h_e(q[0], dqe[0], SLOPE))
        pinned = best["ours_pinned"]
        nq = model.n_q
        M_p = np.array(pinned["first_M_colmajor"]).reshape(nq, nq, order="F")
        out[f"ours_c_vs_numpy_M_{domain}"] = rel_diff(M_p, model.M(domain, q[0]))
        out[f"ours_c_vs_numpy_h_{domain}"] = rel_diff(
            np.array(pinned["first_h"]), model.h(domain, q[0], dqe[0, nt:], SLOPE)
        )
        if pin_model is None or perm is None:
            return out
        import pinocchio as pin

        data = pin_model.createData()
        dm = dh = 0.0
        for s in range(3):
            x = np.empty(nqe)
            v = np.empty(nqe)
            x[perm] = qe[s]
            v[perm] = dqe[s]
            # Python's pin.crba returns the symmetric matrix (the C++ fills the upper part).
            M_pin = pin.crba(pin_model, data, x)[np.ix_(perm, perm)]
            h_pin = pin.nonLinearEffects(pin_model, data, x, v)[perm]
            dm = max(dm, rel_diff(model.M_e(q[s]), M_pin))
            dh = max(dh, rel_diff(model.h_e(q[s], dqe[s], SLOPE), h_pin))
        out["numpy_M_e_vs_pin_crba"] = dm
        out["numpy_h_e_vs_pin_nle"] = dh
        if "pin" in best:
            p = best["pin"]
            M_pc = np.array(p["first_M_colmajor"]).reshape(nqe, nqe, order="F")[np.ix_(perm, perm)]
            out["ours_c_vs_pinocchio_c_M"] = rel_diff(M_c, M_pc)
            out["ours_c_vs_pinocchio_c_h"] = rel_diff(h_c, np.array(p["first_h"])[perm])
        return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--states", type=int, default=10_000, help="states per loop (>= 10000)")
    parser.add_argument("--reps", type=int, default=10, help="repetitions per native run")
    parser.add_argument("--rounds", type=int, default=5, help="alternating native rounds")
    parser.add_argument("--map-reps", type=int, default=5, help="repetitions of f.map(N)")
    parser.add_argument("--py-calls", type=int, default=2000, help="calls per Python loop")
    parser.add_argument("--py-reps", type=int, default=5, help="repetitions of Python loops")
    parser.add_argument("--seed", type=int, default=20240521)
    parser.add_argument("--skip-build", action="store_true", help="skip the build timings")
    args = parser.parse_args()
    from modelgen.compiler import PORTABLE_ENV

    os.environ[PORTABLE_ENV] = "1"  # before the first build: see C_FLAGS above
    if args.states < 10_000:
        parser.error("--states must be >= 10000 (timer resolution and loop overhead)")

    log("machine and toolchains")
    doc: dict[str, Any] = {"machine": machine_info()}
    bench = Bench(args)
    from modelgen.compiler import C_FLAGS as LIB_FLAGS
    from modelgen.compiler import build_flags

    doc["settings"] = {
        "states": args.states,
        "repetitions_per_run": args.reps,
        "rounds": args.rounds,
        "map_repetitions": args.map_reps,
        "python_calls": args.py_calls,
        "python_repetitions": args.py_reps,
        "seed": args.seed,
        "statistic": "minimum over repetitions and rounds",
        "model_library_flags": list(build_flags(LIB_FLAGS)),
        "timing_ours_cmd": bench.ours_cmd,
        "timing_pinocchio_cmd": bench.pin_cmd,
        "casadi_map_source": "both: external (compiled library, the one that matters) and sx",
    }
    doc["models"] = {}
    for name in args.models:
        try:
            doc["models"][name] = bench.model(name)
        except RuntimeError as exc:
            bench.problems.append(f"{name}: {exc}")
            log(f"ERROR: {name}: {exc}")
    doc["problems"] = bench.problems
    print(json.dumps(doc, indent=2))
    for problem in bench.problems:
        log(f"problem: {problem}")
    return 1 if bench.problems else 0


if __name__ == "__main__":
    sys.exit(main())
