"""A new user's mistakes with ``modelgen`` and ``synth``: one line, exit 2, nothing left.

Each test is one item of the "any robot, any mistake" list: bad numbers on the command
line, output folders that cannot receive results, a build killed half-way, the order of
the commands, the defaults of a walker without knees, and the permissions of what is
written. The fuzz test over whole argument vectors is tests/test_cli_fuzz.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from modelgen.build import build
from modelgen.runtime import GeneratedModel
from synth.cli import EXIT_USAGE, main
from synth.gaits.options import default_options, options_for, rigid_legs
from tests.test_cli import run as modelgen_run

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "threelink.toml"


def _synth(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(code: int, err: str, *needles: str) -> str:
    assert code == EXIT_USAGE, err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("synth: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def walker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The three-link spec copied into an empty working folder (no options file)."""
    monkeypatch.chdir(tmp_path)
    spec = tmp_path / "threelink.toml"
    shutil.copy(SPEC, spec)
    return spec


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--speed", "inf"), ("--speed", "nan"), ("--speed", "-1"), ("--speed", "0"),
     ("--speed", "fast"), ("--intervals", "0"), ("--intervals", "2.5")],
)  # fmt: skip
def test_bad_numbers_are_blamed_on_the_command_line(
    walker: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str
) -> None:
    code, out, err = _synth(["gait", str(walker), flag, value], capsys)
    _one_line(code, err, f"argument {flag}")
    assert out == "" and not (walker.parent / "build").exists()  # nothing built


def test_output_folder_that_is_a_file(walker: Path, capsys: pytest.CaptureFixture[str]) -> None:
    afile = walker.parent / "not-a-folder"
    afile.write_text("x")
    code, _, err = _synth(["gait", str(walker), "--out", str(afile)], capsys)
    _one_line(code, err, str(afile), "is a file")
    proc = modelgen_run("build", str(walker), "--out", str(afile), cwd=walker.parent)
    assert proc.returncode == EXIT_USAGE and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"modelgen: error: {afile}: is a file, not a folder (choose another --out)"
    ]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder(walker: Path, capsys: pytest.CaptureFixture[str]) -> None:
    locked = walker.parent / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        code, _, err = _synth(["gait", str(walker), "--out", str(locked)], capsys)
        _one_line(code, err, str(locked), "not writable")
        proc = modelgen_run("build", str(walker), "--out", str(locked), cwd=walker.parent)
        assert proc.returncode == EXIT_USAGE and "not writable" in proc.stderr
    finally:
        locked.chmod(0o755)
    assert list(locked.iterdir()) == []


def test_a_killed_build_leaves_nothing_for_long(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    pid = int(dead.stdout)  # a process that has ended
    leftover = tmp_path / f".threelink-build-{pid}-x1y2"
    leftover.mkdir()
    (leftover / "libthreelink.so").write_bytes(b"\x7fELF partial")
    live = tmp_path / f".threelink-build-{os.getpid()}-live"  # a build running now
    live.mkdir()
    build(str(SPEC), tmp_path)
    assert not leftover.exists() and live.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [live.name, "threelink"]


def test_written_files_have_normal_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        result = build(str(SPEC), tmp_path / "out")
    finally:
        os.umask(old)
    package = result.package_dir
    assert stat.S_IMODE(package.stat().st_mode) == 0o755
    assert stat.S_IMODE((package / "model.json").stat().st_mode) == 0o644
    lib = next((package / "_build").glob("*.so"))
    assert stat.S_IMODE(lib.stat().st_mode) == 0o755


def test_one_output_convention_for_both_commands(
    walker: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    proc = modelgen_run("build", str(walker), cwd=walker.parent)
    assert proc.returncode == 0, proc.stderr
    assert (walker.parent / "build" / "threelink" / "model.json").is_file()
    code, _, err = _synth(["orbit", str(walker)], capsys)  # finds the same package
    _one_line(code, err, str(walker.parent / "build" / "threelink" / "gait.json"), "no gait yet")
    assert "build:dynamics" not in err  # not derived a second time
    assert not (walker.parent / "threelink").exists()  # nothing beside the spec


def test_rigid_legs_get_a_scuff_window_and_the_knees_a_clearance(walker: Path) -> None:
    threelink = GeneratedModel(build(str(walker)).package_dir)
    fivelink = GeneratedModel(ROOT / "generated" / "fivelink")
    assert rigid_legs(threelink) and not rigid_legs(fivelink)
    rigid, kneed = default_options(threelink), default_options(fivelink)
    assert rigid.clearance == 0.0 and rigid.scuff_window == (0.25, 0.75)
    assert kneed.clearance > 0.0 and kneed.scuff_window is None


def test_one_options_order_for_models_and_specs(tmp_path: Path) -> None:
    fivelink = GeneratedModel(ROOT / "generated" / "fivelink")
    spec = tmp_path / "fivelink.toml"
    assert options_for(fivelink, spec=spec).source.endswith("builtin/fivelink.toml")
    beside = tmp_path / "fivelink.gait.toml"
    beside.write_text("[gait]\nspeed = 0.5\n")
    assert options_for(fivelink, spec=spec).source == str(beside)
    given = tmp_path / "given.toml"
    given.write_text("[gait]\nspeed = 0.4\n")
    assert options_for(fivelink, given, spec).speed == 0.4


def test_infeasible_gait_names_the_binding_option(
    walker: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    walker.with_name("threelink.gait.toml").write_text("[gait]\nclearance = 3.0\nmax_iter = 40\n")
    code, _, err = _synth(["gait", str(walker)], capsys)
    line = _one_line(code, err, "IPOPT did not converge")
    assert "binding: clearance (relax clearance or scuff_window)" in line
    assert not (walker.parent / "build").exists()


def _fivelink_copy(tmp_path: Path) -> Path:
    """fivelink built into ``tmp_path`` with the stored gait and orbit beside it."""
    package = build("fivelink", tmp_path).package_dir
    for name in ("gait.json", "orbit.json"):
        shutil.copy(ROOT / "generated" / "fivelink" / name, package / name)
    return package


def test_a_new_gait_makes_the_orbit_stale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    package = _fivelink_copy(tmp_path)
    gait = json.loads((package / "gait.json").read_text())
    gait["x"][0][0] += 1e-9  # re-optimized: another gait
    (package / "gait.json").write_text(json.dumps(gait))
    design_before = (package / "design.json").exists()
    code, _, err = _synth(["design", "fivelink", "--out", str(tmp_path)], capsys)
    line = _one_line(code, err, "orbit.json: gait_hash: computed from another gait")
    assert line.endswith(f"(refresh: synth orbit fivelink --out {tmp_path})")
    assert (package / "design.json").exists() == design_before


def test_nothing_to_design_overwrites_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    package = _fivelink_copy(tmp_path)
    (package / "design.json").write_text("kept\n")
    argv = ["design", "fivelink", "--out", str(tmp_path), "--no-controller", "--no-observer"]
    code, _, err = _synth(argv, capsys)
    _one_line(code, err, "nothing to design")
    assert (package / "design.json").read_text() == "kept\n"


def test_a_stale_design_stops_a_bench_in_one_line(tmp_path: Path) -> None:
    record = json.loads((ROOT / "generated" / "biped3d" / "design.json").read_text())
    record["controller"]["orbit_hash"] = "0" * 64
    stale = tmp_path / "design.json"
    stale.write_text(json.dumps(record))
    proc = subprocess.run(
        [sys.executable, "-m", "bench.experiments", "--design", str(stale), "--steps", "1"],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    assert proc.returncode == EXIT_USAGE and proc.stdout == "", proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("bench.experiments: stale or invalid input: biped3d: controller")
    assert "orbit_hash: made for another orbit (000000000000 != " in lines[0]
    assert lines[0].endswith("(refresh: synth design biped3d)")


def _contents(folder: Path) -> dict[str, bytes]:
    """Every file of a package but its compile cache and bytecode, with its bytes."""
    skip = {"_build", "__pycache__"}
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not skip & set(p.relative_to(folder).parts)
    }


def test_an_installed_package_is_never_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """`synth design`, `synth robustness` and `synth run` of an installed package.

    fivelink is taken for installed (:func:`modelgen.locations.is_installed`): the design
    and the measurement go to the user data folder, are read back from there, and the
    package's own files stay as shipped.
    """

    from modelgen import locations
    from synth.experiments import robustness
    from synth.experiments.robustness import RobustnessSettings, file_hash
    from tests.test_robustness import TINY_CHANGES

    package = (ROOT / "generated" / "fivelink").resolve()
    data = tmp_path / "data"
    cache = tmp_path / "cache"  # the compiled libraries stay where they are
    cache.mkdir()
    (package / "_build").mkdir(exist_ok=True)
    (cache / "fivelink").symlink_to(package / "_build")
    monkeypatch.setenv(locations.DATA_ENV, str(data))
    monkeypatch.setenv(locations.CACHE_ENV, str(cache))
    monkeypatch.setattr(locations, "is_installed", lambda folder: Path(folder).resolve() == package)
    # the CLI's defaults, fewer runs: a dataclass (robustness.json's reader resolves the
    # settings' annotation to this name)
    defaults = {f.name: f.default for f in dataclasses.fields(RobustnessSettings)}
    assert dataclasses.MISSING not in defaults.values()  # every field has a plain default
    few = dataclasses.make_dataclass(
        "RobustnessSettings",
        [(name, Any, dataclasses.field(default=TINY_CHANGES.get(name, default)))
         for name, default in defaults.items()],
        bases=(RobustnessSettings,),
        frozen=True,
    )  # fmt: skip
    monkeypatch.setattr(robustness, "RobustnessSettings", few)
    shipped = _contents(package)
    written = data / "fivelink"

    code, out, err = _synth(["design", "fivelink", "--no-observer", "--json"], capsys)
    assert code == 0, err
    design = written / "design.json"
    assert json.loads(out)["file"] == str(design) and design.is_file()

    code, out, err = _synth(["robustness", "fivelink", "--workers", "1", "--json"], capsys)
    assert code == 0, err
    measured = json.loads(out)
    assert measured["file"] == str(written / "robustness.json")
    assert measured["source"].startswith(f"{design} (controller)")  # the design read back
    stored = json.loads((written / "robustness.json").read_text())
    assert stored["lineage"]["design_hash"] == file_hash(design)
    assert {Path(p).parent for p in measured["figures"].values()} == {written}

    argv = ["run", "fivelink", "--steps", "1", "--no-figures", "--out", str(tmp_path / "run")]
    code, out, err = _synth([*argv, "--json"], capsys)
    assert code == 0, err
    run = json.loads(out)
    assert run["source"].startswith(str(design))
    assert run["lineage"] == stored["lineage"] and run["robustness"]["of_stored_design"]
    assert _contents(package) == shipped
