"""Fuzzed command lines of every ``synth`` and ``modelgen`` subcommand, on small models.

Hypothesis draws argument vectors from the real vocabulary (subcommands, models and
spec paths that exist or not, flags with good and bad values, options files valid or
broken, output folders that are folders, files or new). Whatever it draws, the command
returns 0 or 2, never raises, prints at most one error line and no traceback, and a
failing command leaves the working folder as it found it (compile caches aside).
Gait optimizations are cut short by ``max_iter`` in every options file, so each
example takes about a second.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from modelgen.cli import main as modelgen_main
from synth.cli import main as synth_main

SPEC = Path(__file__).resolve().parents[1] / "examples" / "threelink.toml"
#: Examples per command family: enough to reach every flag and most pairs of them.
EXAMPLES = 60

MODELS = ["compass", "threelink.toml", "ghost.toml", "afile", "no_such_robot", "", "sub/"]
NUMBERS = ["inf", "nan", "-1", "0", "0.7", "abc", "1e400", "3", ""]
FOLDERS = ["out", "afile", "deep/er", "ro.toml"]
OPTIONS = {
    "good.toml": "[gait]\nspeed = 0.6\nmax_iter = 2\n",
    "broken.toml": "[gait\nspeed = ",
    "alien.toml": "[walk]\nspeed = 1\n",
    "typed.toml": '[gait]\nspeed = "fast"\nmax_iter = 2\n',
    "bounds.toml": "[gait]\nmax_iter = 2\n[gait.q_bounds]\nqnope = [0, 1]\n",
    "missing.toml": None,
}


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz")
    shutil.copy(SPEC, root / "threelink.toml")
    (root / "threelink.gait.toml").write_text("[gait]\nmax_iter = 2\n")  # no long IPOPT runs
    (root / "afile").write_text("not a folder\n")
    (root / "sub").mkdir()
    for name, text in OPTIONS.items():
        if text is not None:
            (root / name).write_text(text)
    return root


@contextlib.contextmanager
def _inside(folder: Path) -> Iterator[None]:
    before = Path.cwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(before)


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if "_build" not in p.parts}


def _check(main: object, argv: list[str], root: Path, prog: str) -> None:
    before = _tree(root)
    out, err = io.StringIO(), io.StringIO()
    with _inside(root), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)  # type: ignore[operator]
    text = err.getvalue()
    assert code in (0, 2), (argv, code, text)
    assert "Traceback" not in text, (argv, text)
    errors = [ln for ln in text.splitlines() if ln.startswith(f"{prog}: error:")]
    assert len(errors) == (1 if code == 2 else 0), (argv, text)
    if code == 2:
        assert _tree(root) == before, (argv, text, _tree(root) ^ before)


#: Each subcommand's flags and the values drawn for them (``None``: a switch).
SYNTH_FLAGS: dict[str, dict[str, list[str] | None]] = {
    "gait": {"--speed": NUMBERS, "--intervals": NUMBERS, "--options": list(OPTIONS),
             "--out": FOLDERS, "--json": None},
    "orbit": {"--degree": NUMBERS, "--out": FOLDERS, "--json": None},
    "design": {"--options": list(OPTIONS), "--out": FOLDERS, "--json": None,
               "--modulo-yaw": None, "--no-controller": None, "--no-observer": None,
               "--no-yaw-measurements": None},
    "animate": {"--push": ["1,2,3", "1,2", "a,b,c", "nan,0,0", ""], "--step": NUMBERS,
                "--steps": NUMBERS, "--fps": NUMBERS, "--velocity-error": NUMBERS,
                "--experiment": ["push", "nope"], "--results": FOLDERS,
                "--robustness-run": ["basin:0", "x", "7", "paper_push"],
                "-o": ["x.html", "afile", "sub", "deep/er/x.html"], "--out": FOLDERS,
                "--json": None, "--no-cone": None},
}  # fmt: skip
MODELGEN_FLAGS: dict[str, dict[str, list[str] | None]] = {
    "build": {"--out": FOLDERS, "--force": None},
    "show": {"--out": FOLDERS, "--json": None},
    "urdf": {"-o": ["x.urdf", "afile", "deep/er/x.urdf", "sub"]},
    "list": {},
}


@st.composite
def _argv(draw: st.DrawFn, table: dict[str, dict[str, list[str] | None]]) -> list[str]:
    """A command line: a subcommand (rarely an unknown one), a model, its own flags."""
    command = draw(st.sampled_from([*table, "nope"]) if draw(st.booleans()) else
                   st.sampled_from(list(table)))  # fmt: skip
    flags = table.get(command, {})
    names = draw(st.lists(st.sampled_from(sorted(flags)), unique=True)) if flags else []
    argv = [command] if command == "list" else [command, draw(st.sampled_from(MODELS))]
    for name in names:
        values = flags[name]
        argv += [name] if values is None else [name, draw(st.sampled_from(values))]
    if draw(st.integers(0, 9)) == 0:
        argv.append("--bogus")
    return argv


FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


@FUZZ
@given(argv=_argv(SYNTH_FLAGS))
def test_synth_never_raises(workdir: Path, argv: list[str]) -> None:
    _check(synth_main, argv, workdir, "synth")


@FUZZ
@given(argv=_argv(MODELGEN_FLAGS))
def test_modelgen_never_raises(workdir: Path, argv: list[str]) -> None:
    if argv[0] == "build" and "--out" not in argv:
        argv = [*argv, "--out", "out"]  # never into the installed generated/ package
    _check(modelgen_main, argv, workdir, "modelgen")
