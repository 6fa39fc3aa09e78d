"""Benchmark: the gait and synthesis levers of robustness side by side; JSON on stdout.

Each row is one gait variant x one design variant of a built-in model, run end to end by
the ``synth`` commands in a temporary folder (the package's stored files are not
touched): ``synth gait`` with the built-in gait options plus the variant's overrides,
``synth orbit``, ``synth design --modulo-yaw --no-observer`` with the built-in design
settings plus the design variant's overrides, and ``synth robustness`` (friction cone
enforced, the same seed and perturbations for every row). Per row: the gait (step time,
CMT), the design (rho per stride and per step, ``max_k ||A11^k||``, the certified rate of
its W, seconds) and the robustness (survival and basin fractions, push tolerance, the
paper's 70 N push).

Variants are ``key=value`` lists separated by commas (values are TOML), e.g.
``--gaits "" "touchdown_rate=-0.3" "touchdown_rate=-0.3,mu=0.3,clearance=0.04"
--designs "" "method='trace',kappa=3000.0,bfgs_evaluations=300"`` (``""``: the
built-in settings). Each gait variant is solved once (~5 min) for all design variants;
a row takes ~3-6 min more on 2 cores. Progress lines go to stderr.

With ``--stored-gait`` the ``""`` gait variant copies the package's stored gait and
orbit instead of solving them again (design levers on the shipped gait). With ``--keep
DIR`` each row's gait, design, robustness record and push-map figure are kept in
``DIR/g<i>-d<j>/`` (gait variant i, design variant j, from 0): the push maps across
gaits, to look at side by side.

Usage: ``python -m bench.levers [MODEL] [--gaits V ...] [--designs V ...] [--n N]
[--eps E ...] [--workers W] [--stored-gait] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

from modelgen.build import GENERATED_FILES
from synth.design.settings import builtin_settings_path
from synth.gaits.gait import Gait
from synth.gaits.options import builtin_options_path


def _overrides(variant: str) -> dict[str, Any]:
    """``"a=1,b='x',c=[0.3,0.45]"`` -> ``{"a": 1, "b": "x", "c": [0.3, 0.45]}``.

    Items are split at the commas outside brackets and braces; each value is parsed as
    TOML.
    """
    items, depth, current = [], 0, ""
    for char in variant:
        depth += char in "[{"
        depth -= char in "]}"
        if char == "," and depth == 0:
            items.append(current)
            current = ""
        else:
            current += char
    items.append(current)
    out: dict[str, Any] = {}
    for item in filter(None, (part.strip() for part in items)):
        key, _, value = item.partition("=")
        out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _write_toml(tables: dict[str, Any], path: Path) -> Path:
    """A TOML file of ``{table: {key: value}}``; nested tables are written inline."""
    lines: list[str] = []
    for table, fields in tables.items():
        lines.append(f"[{table}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in fields.items())
    path.write_text("\n".join(lines) + "\n")
    return path


def _synth(args: list[str]) -> dict[str, Any]:
    """One ``synth`` command with ``--json``; its record, or raise with its last line."""
    done = subprocess.run(
        [sys.executable, "-m", "synth.cli", *args, "--json"], capture_output=True, text=True
    )
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"synth {args[0]}: {last}")
    return json.loads(done.stdout)


def _copy_stored(model: str, folder: Path) -> dict[str, Any]:
    """Copy the package's model, gait and orbit (not its design) into ``folder/model``.

    Returns the gait's step time, CMT and step length.
    """
    package = Path(importlib.import_module(f"generated.{model}").__file__).parent
    target = folder / model
    target.mkdir()
    for name in (*GENERATED_FILES, "gait.json", "orbit.json"):
        shutil.copy2(package / name, target / name)
    gait = Gait.load(target / "gait.json")
    return {key: getattr(gait, key) for key in ("step_time", "cmt", "step_length")}


def _solve_gait(
    model: str, gait: str, folder: Path, args: argparse.Namespace, log: Any
) -> dict[str, Any]:
    """The gait variant's gait and orbit in ``folder/model``; its step time, CMT, length."""
    if args.stored_gait and not gait:
        log("levers: [stored gait]: copying the package's gait and orbit")
        return _copy_stored(model, folder)
    gait_options = tomllib.loads(builtin_options_path(model).read_text())
    gait_options["gait"].update(_overrides(gait))
    gait_file = _write_toml(gait_options, folder / "gait.toml")
    log(f"levers: [{gait}]: gait ...")
    g = _synth(["gait", model, "--options", str(gait_file), "--out", str(folder)])
    log("levers: orbit ...")
    _synth(["orbit", model, "--out", str(folder)])
    return {key: g.get(key) for key in ("step_time", "cmt", "step_length")}


#: The files of a row that ``--keep`` keeps.
KEPT_FILES = (
    "gait.json", "design.json", "robustness.json", "robustness_push_map.png",
    "robustness_convergence.png",
)  # fmt: skip


def _row(
    model: str, gait_folder: Path, design: str, args: argparse.Namespace, log: Any,
    keep: Path | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Design and robustness of ``design`` on the gait and orbit in ``gait_folder/model``.

    ``keep``: a folder to copy the row's ``KEPT_FILES`` into (those that were written).
    """
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-levers-") as tmp:
        folder = Path(tmp)
        shutil.copytree(gait_folder / model, folder / model)
        design_options = tomllib.loads(builtin_settings_path(model).read_text())
        design_options.setdefault("controller", {}).update(_overrides(design))
        design_file = _write_toml(design_options, folder / "design.toml")
        out = ["--out", str(folder)]
        row: dict[str, Any] = {"design_variant": design}
        try:
            log(f"levers: [{design}]: design ...")
            d = _synth(
                ["design", model, "--options", str(design_file), "--modulo-yaw",
                 "--no-observer", *out],
            )["controller"]  # fmt: skip
            row["design"] = {
                "rho_per_stride": d["spectral_radius_final"],
                "rho_per_step": d["spectral_radius_final"] ** 0.5,
                "max_k_norm_A11_power_k": d["transient_bound"],
                # ||L^-1 A L|| with the design's W (I <= W <= kappa I): below 1 a quadratic
                # Lyapunov function falls every stride, which tracks push tolerance
                "certified_rate": d.get("certified_rate"),
                "seconds": d["seconds"],
                "reason": d["reason"],
            }
            log("levers: robustness ...")
            eps = [str(e) for e in args.eps]
            workers = [] if args.workers is None else ["--workers", str(args.workers)]
            r = _synth(["robustness", model, "--n", str(args.n), "--eps", *eps, *workers, *out])
            row["robustness"] = {
                key: r[key] for key in ("survival", "basin", "push_tolerance", "paper_push")
            }
        except RuntimeError as exc:
            row["failed"] = str(exc)
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            for name in KEPT_FILES:
                if (folder / model / name).is_file():
                    shutil.copy2(folder / model / name, keep / name)
            row["kept"] = str(keep)
    row["seconds"] = time.perf_counter() - start
    return row


def _gait_rows(
    model: str, index: int, gait: str, args: argparse.Namespace, log: Any
) -> list[dict[str, Any]]:
    """Every design variant on gait variant ``index`` (``gait``), solved once for all."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-levers-gait-") as tmp:
        try:
            info = _solve_gait(model, gait, Path(tmp), args, log)
        except RuntimeError as exc:
            return [{"gait_variant": gait, "failed": str(exc)}]
        gait_seconds = time.perf_counter() - start
        rows = []
        for j, design in enumerate(args.designs):
            row = {"gait_variant": gait, "gait": info, "gait_seconds": gait_seconds}
            keep = None if args.keep is None else args.keep / f"g{index}-d{j}"
            row.update(_row(model, Path(tmp), design, args, log, keep))
            # the whole row on one line: a later row's failure does not lose this one
            log(f"levers: row done in {row['seconds']:.0f} s: {json.dumps(row, default=str)}")
            rows.append(row)
        return rows


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default="biped3d")
    parser.add_argument("--gaits", nargs="+", default=[""])
    parser.add_argument("--designs", nargs="+", default=[""])
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--eps", type=float, nargs="+", default=[0.01, 0.03])
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument(
        "--stored-gait",
        action="store_true",
        help='the "" gait variant uses the package\'s stored gait and orbit instead of '
        "solving them again (design levers only, ~5 min less per row)",
    )
    parser.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="keep each row's gait, design, robustness record and push-map figure in "
        "DIR/g<i>-d<j>/",
    )
    args = parser.parse_args(argv)

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    for variant in (*args.gaits, *args.designs):  # refuse a malformed variant before any row
        try:
            _overrides(variant)
        except (tomllib.TOMLDecodeError, ValueError) as exc:
            parser.error(f"variant {variant!r}: {exc}")
    start = time.perf_counter()
    rows = [
        row for i, g in enumerate(args.gaits) for row in _gait_rows(args.model, i, g, args, log)
    ]
    out = {
        "model": args.model,
        "settings": {"n": args.n, "eps": args.eps, "mu": "synth robustness default"},
        "rows": rows,
        "total_seconds": time.perf_counter() - start,
    }
    print(json.dumps(out, indent=1, allow_nan=True, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
