"""The ``synth`` command end to end on a robot that is not built in (the three-link walker).

``examples/threelink.toml`` is built into a temporary folder, then ``synth gait`` and
``synth orbit`` run on it as a user would (in-process ``main``, same code path as the
console script). The orbit's exactness is re-measured from the written file with other
random xi, and A11 is checked against central differences of the event-located
Poincare map; bad inputs give exit code 2, one stderr line, and no output file.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from modelgen.runtime import GeneratedModel
from synth.cli import EXIT_USAGE, main
from synth.cycle import Section
from synth.design.results import orbit_hash
from synth.experiments.run_record import load_run
from synth.gaits.closed_loop import measure_exactness
from synth.gaits.gait import load_gait
from synth.gaits.orbit import load_orbit
from synth.sim.poincare_map import fd_jacobian
from synth.spectra import eigenvalues
from tests.records import measurement
from tests.tolerances import WALKER_A11_FD_ATOL

SPEC = Path(__file__).resolve().parents[1] / "examples" / "threelink.toml"
#: Exactness targets of the issue, relative (as tests/test_orbit.py).
PERIODICITY_REL = 1e-7
INVARIANCE_REL = 1e-7
#: Seed of the re-measured invariance (the CLI uses seed 0).
SEED = 7
#: Central-difference step of the A11 check (rad, rad/s), as tests/test_linearization.py.
FD_STEP = 1e-5
#: DOP853 tolerances of those map evaluations.
SIM_TOL = 1e-12
#: The nonlinear walk against the linear certificate: terms of second order in a 1e-4
#: start, relative (the map's curvature ~1e2 times the start).
SECOND_ORDER_REL = 0.05


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def walker(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Gait and orbit of the walker from the CLI (JSON summaries, package folder)."""
    import contextlib
    import io

    root = tmp_path_factory.mktemp("walker")
    spec = root / "threelink.toml"
    shutil.copy(SPEC, spec)
    shutil.copy(SPEC.with_name("threelink.gait.toml"), root / "threelink.gait.toml")
    results = {}
    for command in ("gait", "orbit"):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main([command, str(spec), "--out", str(root / "build"), "--json"])
        assert code == 0, err.getvalue()
        results[command] = json.loads(out.getvalue())
        results[f"{command}_stderr"] = err.getvalue()
    results["package"] = root / "build" / "threelink"
    return results


def test_walker_gait_from_cli(walker: dict[str, Any]) -> None:
    g = walker["gait"]
    model = GeneratedModel(walker["package"])
    gait = load_gait(model)  # the file the CLI wrote, for this build's hash
    assert g["ipopt_status"] == "Solve_Succeeded"
    assert g["file"] == str(walker["package"] / "gait.json")
    assert g["speed"] == pytest.approx(0.7, rel=1e-7)  # threelink.gait.toml
    assert g["step_time"] == gait.step_time and g["cmt"] == gait.cmt
    assert gait.options["scuff_window"] == [0.25, 0.75]
    # the impact closes the step: Delta(x(T)) = x(0) (one domain, legs swap)
    x_plus, _ = model.impact(gait.domains[0], gait.xT)
    np.testing.assert_allclose(x_plus, gait.x0, rtol=0, atol=1e-6)
    # one progress line per stage, with seconds
    stages = [ln.split()[0] for ln in walker["gait_stderr"].splitlines() if ln.endswith(" s")]
    for stage in ("model", "options", "gait"):
        assert stage in stages


def test_walker_orbit_is_exact(walker: dict[str, Any]) -> None:
    o = walker["orbit"]
    assert o["periodicity_error"] <= PERIODICITY_REL
    assert o["invariance_error"] <= INVARIANCE_REL
    model = GeneratedModel(walker["package"])
    orbit = load_orbit(model)  # what `synth orbit` wrote
    t, x, u = orbit.samples(120)
    periodicity, invariance = measure_exactness(
        model, orbit.controller, orbit.domain, orbit.x0, x, u, trials=10, seed=SEED
    )
    assert periodicity <= PERIODICITY_REL, periodicity
    assert invariance <= INVARIANCE_REL, invariance


def test_walker_a11_spectrum_matches_fd(walker: dict[str, Any]) -> None:
    """The CLI's A11 eigenvalues vs those of central differences of the map (reduced)."""
    model = GeneratedModel(walker["package"])
    orbit = load_orbit(model)
    P = fd_jacobian(
        model=model,
        controller=orbit.controller,
        domain=orbit.domain,
        x=orbit.x0,
        eps=FD_STEP,
        rtol=SIM_TOL,
        atol=SIM_TOL,
    )
    section = Section.at(model, orbit.domain, orbit.x0)
    A11 = np.delete(P, section.dependent, axis=0) @ section.tangent(orbit.x0)
    fd = eigenvalues(A11)
    cli = np.array([complex(re, im) for re, im in walker["orbit"]["A11_eigenvalues"]])
    np.testing.assert_allclose(cli, fd, rtol=0, atol=WALKER_A11_FD_ATOL)
    assert walker["orbit"]["A11_spectral_radius"] == pytest.approx(abs(fd[0]), abs=1e-6)
    assert walker["orbit"]["A11_spectral_radius"] < 1.0  # the walker's orbit is stable


def test_walker_stride_layer_speeds_up_its_scalar_map(walker: dict[str, Any]) -> None:
    """A planar walker's stride-level layer: one domain, a one-dimensional restricted map.

    The certificate rechecks in numpy, the layer's map is faster than the walker's own,
    and the nonlinear walk from a small start off the orbit keeps the certificate's
    bound ``sqrt(cond W) r^k`` (to the second-order terms of a 1e-4 start).
    """
    from synth.design.event import design_event_layer, stride_map
    from synth.design.options import EventOptions
    from synth.sim.hybrid import simulate_steps
    from synth.synthesis.periodic import check_periodic

    model = GeneratedModel(walker["package"])
    orbit = load_orbit(model)
    layer = design_event_layer(orbit, orbit.controller, EventOptions())
    K = tuple(layer.update.gains[d] for d in layer.update.basis.cycle)
    check_periodic(layer.A, layer.B, K, layer.W, layer.rate, layer.kappa)
    own = walker["orbit"]["A11_spectral_radius"]
    assert layer.spectral_radius < own, (layer.spectral_radius, own)
    assert abs(eigenvalues(stride_map(layer.A, layer.B, K))[0]) == pytest.approx(
        layer.spectral_radius, rel=1e-9
    )
    x0 = orbit.x0.copy()
    x0[model.n_q :] *= 1.0 + 1e-4  # on the section: the post-impact positions kept
    d0 = float(np.linalg.norm(x0 - orbit.x0))
    steps = list(
        simulate_steps(model, orbit.controller, orbit.domain, x0, steps=6, update=layer.update)
    )
    bound = np.sqrt(layer.w_condition) * layer.rate ** np.arange(1, 7) * d0
    d = np.array([np.linalg.norm(r.x_plus - orbit.x0) for r in steps])
    assert np.all(d <= bound * (1 + SECOND_ORDER_REL) + SIM_TOL), (d, bound)


def test_rerun_reuses_the_build(walker: dict[str, Any]) -> None:
    """The same spec again: the content hash matches, nothing is rebuilt."""
    from synth.cli import resolve_target

    spec = walker["package"].parents[1] / "threelink.toml"
    target = resolve_target(str(spec), walker["package"].parent)
    assert target.cached and target.model.package_dir == walker["package"]


def test_bad_degree(walker: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> None:
    spec = walker["package"].parents[1] / "threelink.toml"
    argv = ["orbit", str(spec), "--out", str(walker["package"].parent), "--degree", "3"]
    _one_line_error(*_run(argv, capsys), "--degree")


# ---------------------------------------------------------------------- bad input
def _one_line_error(code: int, out: str, err: str, *needles: str) -> None:
    assert code == EXIT_USAGE
    assert out == ""
    lines = err.strip().splitlines()
    assert lines[-1].startswith("synth: error: ")
    assert sum(ln.startswith("synth: error:") for ln in lines) == 1
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[-1], lines[-1]


def test_unknown_model(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_error(*_run(["gait", "no_such_robot"], capsys), "no_such_robot", "unknown model")


def test_missing_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "ghost.toml"
    _one_line_error(*_run(["orbit", str(path)], capsys), str(path))


def test_malformed_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(SPEC.read_text().replace("mass = 15.0", 'mass = "heavy"'))
    _one_line_error(*_run(["gait", str(spec), "--out", str(tmp_path)], capsys), str(spec))
    assert not (tmp_path / "threelink").exists()


def _copy_walker(tmp_path: Path, options: str) -> Path:
    spec = tmp_path / "threelink.toml"
    shutil.copy(SPEC, spec)
    (tmp_path / "threelink.gait.toml").write_text(options)
    return spec


def test_malformed_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    spec = _copy_walker(tmp_path, "[gait]\nspeed = -0.7\n")
    result = _run(["gait", str(spec)], capsys)
    _one_line_error(*result, str(tmp_path / "threelink.gait.toml"), "gait.speed")
    assert not (tmp_path / "build").exists()  # the model built for it is gone again


def test_gait_not_converged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    text = SPEC.with_name("threelink.gait.toml").read_text() + "max_iter = 3\n"
    spec = _copy_walker(tmp_path, text)
    result = _run(["gait", str(spec)], capsys)
    _one_line_error(*result, "threelink", "IPOPT did not converge")
    assert not (tmp_path / "build").exists()


def test_orbit_without_gait(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    spec = _copy_walker(tmp_path, "[gait]\n")
    result = _run(["orbit", str(spec)], capsys)
    gait = tmp_path / "build" / "threelink" / "gait.json"
    _one_line_error(*result, str(gait), f"run synth gait {spec} first")
    assert not (tmp_path / "build").exists()
    assert not (tmp_path / "threelink" / "orbit.json").exists()


# ---------------------------------------------------------------------- synth run
#: The keys result.json documents (synth/experiments/pipeline.py).
RUN_KEYS = {"model", "lineage", "stages", "controller", "observer", "figures", "experiments",
            "spectra", "source", "robustness", "paper", "settings", "figures_skipped",
            "animations", "animations_skipped"}  # fmt: skip
#: Every experiment record holds at least these.
EXPERIMENT_KEYS = {"survived", "steps", "final_distance", "final_estimation_error", "failure",
                   "physical"}  # fmt: skip


def test_run_on_the_walker(
    walker: dict[str, Any], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`synth run` end to end on the walker: cached stages, honest falls, result files."""
    root = walker["package"].parents[1]
    monkeypatch.chdir(root)  # the spec builds into ./build, where the fixture built it
    out = root / "results"
    code, stdout, err = _run(
        ["run", str(root / "threelink.toml"), "--steps", "2", "--out", str(out), "--json"], capsys
    )
    assert code == 0, err
    record = json.loads(stdout)
    assert RUN_KEYS <= set(record)
    stages = record["stages"]
    stage_names = ("model", "gait", "orbit", "spectra", "design", "experiments", "figures",
                   "animations")  # fmt: skip
    for stage in stage_names:
        assert stage in stages and stages[stage]["seconds"] >= 0, stage
        assert f"  {stage}" in err  # one progress line per stage
    assert stages["gait"]["cached"] and stages["orbit"]["cached"]  # the fixture's files
    model = GeneratedModel(walker["package"])
    assert record["lineage"]["model_hash"] == model.meta["hash"]
    assert record["lineage"]["orbit_hash"] == orbit_hash(load_orbit(model))
    assert record["lineage"]["design_hash"] == ""  # no design file
    assert record["controller"] is None and "no design file" in record["source"]
    assert set(record["experiments"]) == {"velocity_error", "push", "initial_controller"}
    for name, exp in record["experiments"].items():
        assert EXPERIMENT_KEYS <= set(exp), name
        if not exp["survived"]:  # a fall is said, with its step and error class
            assert exp["failure"]["step"] >= 1 and exp["failure"]["error"]
        else:
            assert exp["steps"] == 2
    # what was printed is what was written; no partial folder is left
    written = load_run(out)  # result.json, typed
    assert written.experiments == record["experiments"] and written.source == record["source"]
    assert sorted(p.name for p in root.iterdir() if "partial" in p.name) == []
    report = (out / "report.md").read_text()
    assert report.startswith("# synth run threelink") and "| velocity_error |" in report
    for name in record["figures"].values():
        assert (out / name).is_file()
    assert set(record["figures"]) | set(record["figures_skipped"]) >= {"fig2_phase", "fig3_phase"}
    # an animation of every walk that completed a step, linked from the report
    pages = record["animations"]
    assert set(pages) | set(record["animations_skipped"]) == set(record["experiments"])
    for name, exp in record["experiments"].items():  # a fall shows the state it fell in
        assert name in pages or exp["steps"] == 0, name
    for name, page in pages.items():
        assert page == f"walk_{name}.html" and f"]({page})" in report
        assert "<script>" in (out / page).read_text()
    for name, why in record["animations_skipped"].items():
        assert f"- {name}: none ({why})" in report


def test_run_reads_the_stored_robustness_measurement(
    walker: dict[str, Any], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A stored robustness.json is summarized, said to be of this design or not; a
    malformed one is left out."""
    root = walker["package"].parents[1]
    monkeypatch.chdir(root)
    model = GeneratedModel(walker["package"])
    ours = {"model_hash": model.meta["hash"], "orbit_hash": orbit_hash(load_orbit(model)),
            "design_hash": ""}  # fmt: skip
    stored = walker["package"] / "robustness.json"
    argv = ["run", str(root / "threelink.toml"), "--steps", "1", "--no-figures", "--json",
            "--out", str(root / "with_robustness")]  # fmt: skip
    seen = {}
    try:
        for case, text in [
            ("ours", json.dumps(measurement("threelink", ours).to_json())),
            ("other", json.dumps(measurement("threelink").to_json())),
            ("broken", "{"),
        ]:
            stored.write_text(text)
            code, stdout, err = _run(argv, capsys)
            assert code == 0, err
            seen[case] = json.loads(stdout)["robustness"]
            if case == "ours":  # --no-figures: neither figures nor animations
                record = json.loads(stdout)
                assert record["animations"] == {} and "animations" not in record["stages"]
                assert not list((root / "with_robustness").glob("*.html"))
    finally:
        stored.unlink()
    expected = measurement("threelink", ours).to_json()
    keys = ("basin", "survival", "push_tolerance", "paper_push", "settings", "source")
    assert seen["ours"] == {**{k: expected[k] for k in keys}, "of_stored_design": True}
    assert seen["other"]["of_stored_design"] is False
    assert seen["broken"] is None


def test_run_stops_in_one_line_and_leaves_nothing(
    walker: dict[str, Any], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    root = walker["package"].parents[1]
    monkeypatch.chdir(root)
    design = walker["package"] / "design.json"
    design.write_text("{")  # a broken design file: the design stage fails
    out = root / "failed"
    try:
        code, stdout, err = _run(["run", str(root / "threelink.toml"), "--out", str(out)], capsys)
    finally:
        design.unlink()
    _one_line_error(code, stdout, err, "design.json", "invalid JSON")
    assert not out.exists() and not [p for p in root.iterdir() if "partial" in p.name]
    assert (walker["package"] / "orbit.json").is_file()  # earlier results stay
    for argv, needle in [
        (["run", "nosuchmodel"], "unknown model"),
        (["run", "biped3d", "--steps", "0"], "--steps"),
        (["run", "biped3d", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler: only with"),
    ]:
        _one_line_error(*_run(argv, capsys), needle)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--no-controller"], "drop --no-controller"),
        (["--modulo-yaw"], "drop --[no-]modulo-yaw"),
        (["--no-yaw-measurements"], "drop --[no-]yaw-measurements"),
    ],
)
def test_design_without_yaw_refuses_other_parts(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """`--observer-without-yaw` designs one part alone: other part flags are one line."""
    base = ["design", "biped3d", "--observer-without-yaw", "no_yaw"]
    _one_line_error(*_run(base + argv, capsys), "--observer-without-yaw", needle)


def test_design_without_yaw_offers_the_measurement_sets() -> None:
    """The CLI's choices are the design's measurement sets (the CLI loads no design code)."""
    import argparse

    from synth.cli import COMMANDS
    from synth.design.options import MODULO_YAW_SETS

    parser = argparse.ArgumentParser()
    next(c for c in COMMANDS if c.name == "design").configure(parser)
    (action,) = [a for a in parser._actions if a.dest == "observer_without_yaw"]
    assert tuple(action.choices or ()) == tuple(MODULO_YAW_SETS)


def test_design_without_yaw_on_a_planar_model(capsys: pytest.CaptureFixture[str]) -> None:
    _one_line_error(
        *_run(["design", "fivelink", "--observer-without-yaw", "no_yaw_gyro"], capsys),
        "fivelink: has no yaw coordinate",
    )


def test_run_lists_the_walks_without_yaw_angles_with_their_measurements(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`synth run biped3d`: the stored observers without the IMU yaw angles walk as
    experiments of their own name, each record naming its measurement set; result.json
    carries their designs beside the loop's observer."""
    from synth.design.options import MODULO_YAW_SETS

    out = tmp_path / "run"
    argv = ["run", "biped3d", "--steps", "1", "--no-figures", "--out", str(out), "--json"]
    code, stdout, err = _run(argv, capsys)
    assert code == 0, err
    record = json.loads(stdout)
    written = load_run(out)
    for name, gyro in MODULO_YAW_SETS.items():
        experiment = written.experiments[name]
        measured = experiment["measurement"]
        assert measured["components"] == ["roll", "pitch"] + (["yaw_rate"] if gyro else [])
        assert len(measured["bodies"]) == 5
        design = written.modulo_yaw_observers[name]
        assert design["cached"] and design["measurement"] == measured
        assert design["nonlinear"]["passed"]
        assert experiment == record["experiments"][name]
        assert experiment["survived"] and experiment["steps"] == 1
    assert "| observer no_yaw (roll+pitch; A22 modulo yaw)" in (out / "report.md").read_text()


# ---------------------------------------------------------------------- the command table
def _usage(name: str) -> str:
    """The lines of ``synth name`` in the module docstring's usage block, joined."""
    import synth.cli

    block = (synth.cli.__doc__ or "").split("Usage::")[1].split("``MODEL``")[0]
    lines, inside = [], False
    for line in block.splitlines():
        words = line.split()
        if words[:1] == ["synth"]:
            inside = words[1] == name
        if inside:
            lines.append(line)
    return " ".join(lines)


def test_the_usage_shows_every_command_and_flag() -> None:
    import argparse
    import re

    from synth.cli import COMMANDS

    for cmd in COMMANDS:
        shown = set()
        for negatable, flag in re.findall(r"--(\[no-\])?([a-z][a-z-]*)", _usage(cmd.name)):
            shown |= {f"--{flag}", f"--no-{flag}"} if negatable else {f"--{flag}"}
        parser = argparse.ArgumentParser(prog=f"synth {cmd.name}")
        cmd.configure(parser)
        flags = set(re.findall(r"--[a-z][a-z-]*", parser.format_usage())) - {"--help"}
        assert flags <= shown, f"synth {cmd.name}: the usage text lacks {sorted(flags - shown)}"


def test_each_data_file_is_named_in_one_place() -> None:
    """A model's data files are spelled only by their path helpers, nowhere else in synth."""
    import ast

    from modelgen.build import DATA_FILES

    root = Path(__file__).resolve().parents[1] / "synth"
    names = {name for name in DATA_FILES if name.endswith(".json")}
    found: dict[str, list[str]] = {name: [] for name in names}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in names:
                found[node.value].append(f"{path.relative_to(root.parent)}:{node.lineno}")
    assert all(len(where) == 1 for where in found.values()), found


def test_one_default_for_the_yaw_choices(tmp_path: Path) -> None:
    """`synth design`, `synth run` and RunSettings leave modulo yaw to the design settings."""
    import argparse
    import importlib

    from synth.cli import COMMANDS
    from synth.design.options import ControllerOptions, ObserverOptions
    from synth.experiments.pipeline import RunSettings
    from synth.experiments.stages import design_options

    for cmd in (c for c in COMMANDS if c.name in ("design", "run")):
        parser = argparse.ArgumentParser()
        cmd.configure(parser)
        unset = parser.parse_args(["fivelink"])
        assert (unset.modulo_yaw, unset.yaw_measurements) == (None, None), cmd.name
        given = parser.parse_args(["fivelink", "--modulo-yaw", "--no-yaw-measurements"])
        assert (given.modulo_yaw, given.yaw_measurements) == (True, False), cmd.name
    run = RunSettings(out=tmp_path)
    assert (run.modulo_yaw, run.yaw_measurements) == (None, None)
    fivelink = importlib.import_module("generated.fivelink").model
    ctl, obs = design_options(fivelink)  # no settings file: the options' own defaults
    assert ctl.modulo_yaw == ControllerOptions().modulo_yaw
    assert obs.yaw_measurements == ObserverOptions().yaw_measurements
    settings = tmp_path / "design.toml"
    settings.write_text("[controller]\nmodulo_yaw = true\n[observer]\nyaw_measurements = false\n")
    ctl, obs = design_options(fivelink, path=settings)
    assert ctl.modulo_yaw and not obs.yaw_measurements
    ctl, obs = design_options(fivelink, path=settings, modulo_yaw=False, yaw_measurements=True)
    assert not ctl.modulo_yaw and obs.yaw_measurements


def test_run_records_the_choices_of_a_redesign(
    walker: dict[str, Any], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`synth run --redesign` writes result.json with the yaw choices its design used."""
    root = walker["package"].parents[1]
    monkeypatch.chdir(root)
    out = root / "redesigned"
    argv = ["run", str(root / "threelink.toml"), "--redesign", "--steps", "1", "--no-figures",
            "--no-modulo-yaw", "--out", str(out), "--json"]  # fmt: skip
    try:
        code, stdout, err = _run(argv, capsys)
        assert code == 0, err
        record = json.loads(stdout)
        assert record["settings"]["redesign"] is True
        assert record["settings"]["modulo_yaw"] is False
        assert record["settings"]["yaw_measurements"] is True  # the settings' default
        assert json.loads((out / "result.json").read_text())["settings"] == record["settings"]
        assert not record["stages"]["design"]["cached"]
    finally:
        (walker["package"] / "design.json").unlink(missing_ok=True)


def test_run_measures_and_stores_robustness(
    walker: dict[str, Any], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`synth run --robustness` stores the measurement as `synth robustness` does."""
    import functools

    from synth.experiments import robustness
    from tests.test_robustness import TINY_CHANGES

    few = functools.partial(robustness.RobustnessSettings, **TINY_CHANGES)
    monkeypatch.setattr(robustness, "RobustnessSettings", few)  # the defaults, fewer runs
    root, package = walker["package"].parents[1], walker["package"]
    monkeypatch.chdir(root)
    out = root / "measured"
    argv = ["run", str(root / "threelink.toml"), "--robustness", "--steps", "1", "--no-figures",
            "--out", str(out), "--json"]  # fmt: skip
    before = {p.name for p in package.iterdir()}
    try:
        code, stdout, err = _run(argv, capsys)
        assert code == 0, err
        record = json.loads(stdout)
        summary = record["robustness"]
        written = {p.name for p in package.iterdir()} - before
        stored = json.loads(next(package / n for n in written if n.endswith(".json")).read_text())
        assert summary["of_stored_design"] and stored["lineage"] == record["lineage"]
        assert summary["basin"] == stored["basin"] and summary["settings"] == stored["settings"]
        for name in ("push_map", "convergence"):  # the figures, copied into the run's folder
            assert (out / summary[name]).read_bytes() == (package / summary[name]).read_bytes()
    finally:
        for name in {p.name for p in package.iterdir()} - before:
            (package / name).unlink()
