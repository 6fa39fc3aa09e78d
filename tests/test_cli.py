"""The modelgen command: bad input gives one line on stderr and exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.build import builtin_models, default_output_dir, resolve_spec
from modelgen.urdf_export import EXTENDED_BASE_JOINTS, export_urdf

EXIT_USAGE = 2


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "modelgen.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        check=False,
        env={**os.environ},
    )


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == EXIT_USAGE, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_list_names_every_builtin() -> None:
    proc = run("list")
    assert proc.returncode == 0
    for name in builtin_models():
        assert name in proc.stdout


def test_unknown_model() -> None:
    assert_one_line_error(run("build", "no_such_robot"), "no_such_robot", "unknown model")


def test_missing_file(tmp_path: Path) -> None:
    proc = run("build", "missing.toml", cwd=tmp_path)
    assert_one_line_error(proc, str(tmp_path / "missing.toml"), "does not exist")


def test_malformed_spec_leaves_nothing_behind(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = (builtin_models()["fivelink"]).read_text().replace("mass = 12.0", "mass = -12.0", 1)
    assert "mass = -12.0" in text
    bad.write_text(text)
    out = tmp_path / "out"
    assert_one_line_error(run("build", str(bad), "--out", str(out)), f"{bad}: ", "mass", ">= 0")
    assert not out.exists() or not any(out.iterdir())


def test_failed_build_keeps_previous_package(tmp_path: Path) -> None:
    spec = tmp_path / "five.toml"
    spec.write_text((builtin_models()["fivelink"]).read_text())
    out = tmp_path / "out"
    assert run("build", str(spec), "--out", str(out)).returncode == 0
    before = {p.name: p.read_text() for p in (out / "fivelink").iterdir() if p.is_file()}
    # A TOML syntax error: the build must stop at parse and leave the package alone.
    spec.write_text(spec.read_text() + "\n[[bodies]\n")
    assert_one_line_error(run("build", str(spec), "--out", str(out)), "five.toml", "toml")
    after = {p.name: p.read_text() for p in (out / "fivelink").iterdir() if p.is_file()}
    assert after == before
    assert sorted(p.name for p in out.iterdir()) == ["fivelink"]


def test_show_json_and_cached_rebuild(tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run("build", "compass", "--out", str(out))
    assert first.returncode == 0, first.stderr
    for stage in ("parse", "kinematics", "dynamics", "impact", "cse", "emit", "compile"):
        assert stage in first.stdout
    package = out / "compass"
    written = {p.name: p.stat().st_mtime_ns for p in package.iterdir() if p.is_file()}
    second = run("build", "compass", "--out", str(out))
    assert second.returncode == 0 and "cached" in second.stdout
    assert "kinematics" not in second.stdout  # nothing derived again
    assert {p.name: p.stat().st_mtime_ns for p in package.iterdir() if p.is_file()} == written
    shown = json.loads(run("show", "compass", "--out", str(out), "--json").stdout)
    meta = json.loads((package / "model.json").read_text())
    # The content hash depends on the emitted text only: a build elsewhere has the hash of
    # the committed package, and `show` reports what model.json holds.
    committed = json.loads((default_output_dir() / "compass" / "model.json").read_text())
    assert shown["hash"] == meta["hash"] == committed["hash"]
    assert (shown["n_q"], shown["n_x"], shown["n_u"], shown["n_qe"]) == (2, 4, 0, 4)
    assert shown["domains"] == ["stance -> stance"]
    for fname, count in shown["ops_after_cse"].items():
        assert count == meta["functions"][fname]["ops_after_cse"] > 0, fname


def test_show_custom_model_built_with_out(tmp_path: Path) -> None:
    spec = tmp_path / "robots" / "mine.toml"
    spec.parent.mkdir()
    text = builtin_models()["compass"].read_text().replace('name = "compass"', 'name = "mine"', 1)
    spec.write_text(text)
    out = tmp_path / "out"
    assert run("build", str(spec), "--out", str(out)).returncode == 0
    by_name = run("show", "mine", "--out", str(out), "--json")
    by_path = run("show", str(spec), "--out", str(out), "--json")
    assert by_name.returncode == 0 and by_path.returncode == 0, by_name.stderr + by_path.stderr
    assert json.loads(by_name.stdout)["name"] == json.loads(by_path.stdout)["name"] == "mine"
    missing = run("show", "yours", "--out", str(out))
    assert_one_line_error(missing, str(out / "yours"), "no built model")


def test_show_unbuilt_model(tmp_path: Path) -> None:
    assert_one_line_error(run("show", "compass", "--out", str(tmp_path)), "not built")


@pytest.mark.parametrize("name", sorted(builtin_models()))
def test_urdf_export_writes_the_extended_model(name: str, tmp_path: Path) -> None:
    import xml.etree.ElementTree as ET

    target = tmp_path / f"{name}.urdf"
    assert run("urdf", name, "-o", str(target)).returncode == 0
    spec = resolve_spec(name)
    assert target.read_text() == export_urdf(spec)  # the file is the export, byte for byte
    root = ET.parse(target).getroot()
    assert root.tag == "robot" and root.get("name") == name
    moving = [j.get("name") for j in root.iter("joint") if j.get("type") != "fixed"]
    assert moving == [
        *EXTENDED_BASE_JOINTS[spec.dimension],
        *(r.name for r in spec.base_rotations),
        *(j.name for j in spec.joints),
    ]
    fixed = [j.get("name") for j in root.iter("joint") if j.get("type") == "fixed"]
    assert fixed == [p.name for p in spec.points]


def test_forced_rebuild_keeps_data_files(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run("build", "compass", "--out", str(out)).returncode == 0
    (out / "compass" / "gait.json").write_text('{"stored": true}\n')
    assert run("build", "compass", "--out", str(out), "--force").returncode == 0
    assert (out / "compass" / "gait.json").read_text() == '{"stored": true}\n'
