"""The ``modelgen`` command: list, build, show and export robot models.

Bad input prints one line on stderr (``modelgen: error: ...``) and exits with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from modelgen.errors import ModelgenError

__all__ = ["main"]

EXIT_USAGE = 2
#: The model that ``modelgen build`` builds when none is named: the paper's 3D biped.
DEFAULT_MODEL = "biped3d"


def _cmd_list(_args: argparse.Namespace) -> int:
    from modelgen.build import builtin_models, resolve_spec

    for name in builtin_models():
        spec = resolve_spec(name)
        print(
            f"{name:10s} n_q={spec.n_q:<2d} n_u={spec.n_u:<2d} domains={len(spec.domains)}  "
            f"{spec.title}"
        )
    return 0


def _cmd_build(args: argparse.Namespace) -> int:
    from modelgen.build import build

    def progress(stage: str, seconds: float) -> None:
        print(f"  {stage:<11s} {seconds:8.2f} s", flush=True)

    print(f"modelgen build {args.model}", flush=True)
    result = build(args.model, Path(args.out) if args.out else None, args.force, progress)
    state = "up to date (cached)" if result.cached else "built"
    print(
        f"{result.name}: {state} in {result.seconds:.2f} s -> {result.package_dir} "
        f"[sha256:{result.digest[:16]}]"
    )
    return 0


def _package_dir(model: str, out: str | None) -> Path:
    """The package folder of ``model``: a built package's name, a built-in, or a spec path."""
    from modelgen.build import builtin_models, output_dir_for, resolve_spec

    root = output_dir_for(model, out).absolute()
    again = f"modelgen build {model}" + (f" --out {out}" if out else "")
    if model.isidentifier():
        if (root / model / "model.json").exists():
            return root / model
        if model not in builtin_models():
            raise ModelgenError(
                f"{root / model}: no built model {model!r} here "
                f"(build it: modelgen build SPEC.toml --out {root})"
            )
    spec = resolve_spec(model)
    package = root / spec.name
    if not (package / "model.json").exists():
        raise ModelgenError(f"{package}: {spec.name} not built yet (run: {again})")
    return package


def _cmd_show(args: argparse.Namespace) -> int:
    from modelgen.locations import build_dir

    package = _package_dir(args.model, args.out)
    meta = json.loads((package / "model.json").read_text())
    build_info_path = build_dir(package) / "build.json"
    build_info = json.loads(build_info_path.read_text()) if build_info_path.exists() else {}
    functions = meta["functions"]
    ops = {name: f["ops_after_cse"] for name, f in functions.items()}
    summary = {
        "name": meta["name"],
        "title": meta["title"],
        "hash": meta["hash"],
        "dimension": meta["dimension"],
        "n_q": meta["n_q"],
        "n_x": 2 * meta["n_q"],
        "n_u": meta["n_u"],
        "n_qe": meta["n_qe"],
        "coordinates": meta["coordinates"],
        "actuated": meta["actuated"],
        "domains": [f"{d['name']} -> {d['next']}" for d in meta["domains"]],
        "ops_after_cse": {
            "M_e": ops["M_e"],
            "h_e": ops["h_e"],
            **{f"M_{d['name']}": ops[f"M_{d['name']}"] for d in meta["domains"]},
            **{f"h_{d['name']}": ops[f"h_{d['name']}"] for d in meta["domains"]},
        },
        "build_seconds": build_info.get("stages"),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{summary['name']}: {summary['title']}")
    print(f"  hash        sha256:{summary['hash']}")
    planar = " (planar)" if summary["dimension"] == 2 else ""
    print(
        f"  dimensions  n_q={summary['n_q']} n_x={summary['n_x']} n_u={summary['n_u']} "
        f"n_qe={summary['n_qe']}{planar}"
    )
    print(f"  q           ({', '.join(summary['coordinates'])})")
    print(f"  u           ({', '.join(summary['actuated'])})")
    print(f"  domains     {', '.join(summary['domains'])}")
    for name, count in summary["ops_after_cse"].items():
        print(f"  ops {name:<8s}{count:7d}")
    if summary["build_seconds"]:
        total = sum(summary["build_seconds"].values())
        print(f"  last build  {total:.2f} s")
    return 0


def _cmd_urdf(args: argparse.Namespace) -> int:
    from modelgen.build import resolve_spec
    from modelgen.files import write_text_atomic
    from modelgen.urdf_export import export_urdf

    text = export_urdf(resolve_spec(args.model))
    if args.output:
        write_text_atomic(Path(args.output), text)
    else:
        sys.stdout.write(text)
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="modelgen", description="Generate compiled hybrid models of legged robots."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the built-in models").set_defaults(run=_cmd_list)
    b = sub.add_parser("build", help="derive, emit and compile a model")
    b.add_argument(
        "model",
        nargs="?",
        default=DEFAULT_MODEL,
        help=f"built-in model name or path to a .toml description (default: {DEFAULT_MODEL})",
    )
    b.add_argument(
        "--out",
        help="folder receiving <name>/ (default: generated/ for a built-in, ./build for a spec)",
    )
    b.add_argument("--force", action="store_true", help="rebuild even if up to date")
    b.set_defaults(run=_cmd_build)
    s = sub.add_parser("show", help="summarize a built model")
    s.add_argument("model", help="model name (built-in or built with --out), or a spec path")
    s.add_argument(
        "--out",
        help="folder holding <name>/ (default: generated/ for a built-in, ./build for a spec)",
    )
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(run=_cmd_show)
    u = sub.add_parser("urdf", help="export the floating-base model as URDF")
    u.add_argument("model")
    u.add_argument("-o", "--output", help="write to this file instead of stdout")
    u.set_defaults(run=_cmd_urdf)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``modelgen`` console script; returns the exit code."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its one-line usage error
        return int(exc.code or 0)
    try:
        return int(args.run(args))
    except ModelgenError as exc:
        print(f"modelgen: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # a file the user named cannot be read or written
        where = exc.filename if exc.filename is not None else "file system"
        print(f"modelgen: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("modelgen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
