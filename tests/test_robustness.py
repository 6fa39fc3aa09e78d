"""The robustness measurement on fivelink: basin and pushes, determinism, slips, bad input.

Small settings (one size, one or two runs each, a few strides) keep this to seconds;
``python -m synth.cli robustness biped3d`` is the full measurement (bench/README). A
cluster that stays up between two designs runs each measurement on its own design.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from generated.fivelink import model
from synth.cli import EXIT_USAGE, main
from synth.errors import InvalidInput
from synth.experiments.robustness import (
    DIRECTIONS,
    LoopFiles,
    RobustnessFileError,
    RobustnessResult,
    RobustnessSettings,
    RunOutcome,
    RunSpec,
    basin_start,
    execute,
    load_robustness,
    loop_context,
    measure_robustness,
)
from synth.persistence import write_json
from tests.records import measurement

PACKAGE = str(Path(model.package_dir).absolute())
#: A few runs of every kind.
SMALL = RobustnessSettings(
    epsilons=(1e-3,), n=2, strides=3, push_strides=3, push_start=16.0, push_max=64.0,
    push_resolution=16.0, push_map_forces=(40.0,), push_map_onsets=(0.0, 0.5),
    push_map_strides=3,
)  # fmt: skip
#: The fewest runs of every kind: one basin run, one-round push searches.
TINY_CHANGES: dict = dict(
    epsilons=(1e-2,), n=1, modes=("velocities",), feedbacks=("state_feedback",), strides=3,
    push_strides=2, push_step=1, push_start=16.0, push_max=32.0, push_resolution=16.0,
    push_map_forces=(40.0,), push_map_onsets=(0.0,), push_map_strides=2,
)  # fmt: skip
TINY = RobustnessSettings(**TINY_CHANGES)


@pytest.fixture(scope="module")
def results() -> dict:
    return {workers: measure_robustness(model, SMALL, workers=workers) for workers in (1, 2)}


@pytest.fixture(scope="module")
def measured(results: dict) -> dict:
    return {workers: result.to_json(timings=False) for workers, result in results.items()}


def test_same_seed_same_numbers_on_any_number_of_workers(measured: dict) -> None:
    one, two = measured[1], measured[2]
    assert one["settings"].pop("workers") == 1 and two["settings"].pop("workers") == 2
    assert one == two


def test_the_result_has_the_documented_keys(measured: dict) -> None:
    out = measured[1]
    assert set(out["basin"]) == {"0.001"}
    assert set(out["basin"]["0.001"]) == {"state_feedback", "observer"}
    assert set(out["push_tolerance"]) == set(DIRECTIONS)
    assert {"survived", "final_distance", "peak_torque", "peak_friction_ratio"} <= set(
        out["paper_push"]
    )
    assert out["settings"]["mu"] == 0.6 and out["settings"]["seed"] == 0
    assert out["settings"]["n"] == 2
    runs = out["runs"]["basin"]
    assert len(runs) == 1 * 2 * 2 * 2  # sizes x feedbacks x modes x n
    fraction = np.mean([r["converged"] for r in runs if r["feedback"] == "observer"])
    assert out["basin"]["0.001"]["observer"] == fraction
    survived = np.mean([r["survived"] for r in runs if r["feedback"] == "state_feedback"])
    assert out["survival"]["0.001"]["state_feedback"] == survived
    assert out["survival"]["0.001"]["observer"] >= fraction  # converged runs did not fall
    assert len(out["runs"]["push_map"]) == len(DIRECTIONS) * 1 * 2
    # the distance after every stride is kept, the last one is the final distance
    for run in runs:
        assert len(run["distances"]) == run["strides"]
        assert run["final_distance"] == (run["distances"][-1] if run["distances"] else None)
    paper = out["paper_push"]
    assert paper["final_distance"] == (paper["distances"][-1] if paper["distances"] else None)
    assert out["stride_steps"] == 1 and out["modulo_yaw"] is False  # fivelink: one domain
    assert set(out["push_tolerance_contradicted"]) <= set(DIRECTIONS)


def test_every_key_of_the_file_is_documented(measured: dict) -> None:
    from tests.test_docs import documented_keys

    assert set(measured[1]) - documented_keys("robustness.md") == set()


def test_convergence_figure_is_drawn(results: dict, tmp_path) -> None:
    from synth.experiments.figures import robustness_convergence

    path = robustness_convergence(results[1], tmp_path / "convergence.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_stride_layer_comparison_is_drawn(results: dict, tmp_path) -> None:
    from synth.experiments.figures import stride_layer_robustness

    path = stride_layer_robustness(results[1], results[2], tmp_path / "stride_layer.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_map_falls_below_the_tolerance_are_listed() -> None:
    from synth.experiments.robustness import RunOutcome, falls_below_tolerance

    def outcome(force: tuple[float, float, float], onset: float, fell: bool) -> RunOutcome:
        spec = RunSpec("map", "observer", 3, force=force, onset=onset)
        failure = {"error": "ContactInfeasible", "message": "friction", "step": 5, "t": 1.0}
        return RunOutcome(spec, not fell, False, 0, (), failure if fell else None,
                          None, None, None, None, 0.0)  # fmt: skip

    tolerance = {"+x": 80.0, "-x": 187.0, "+y": None, "-y": 50.0}
    runs = [
        outcome((-100.0, 0.0, 0.0), 0.0, True),  # below -x's 187 N: listed
        outcome((-75.0, 0.0, 0.0), 0.0, True),  # listed
        outcome((-50.0, 0.0, 0.0), 0.5, True),  # a later onset: not the tolerance's setting
        outcome((100.0, 0.0, 0.0), 0.0, True),  # above +x's 80 N: consistent
        outcome((40.0, 0.0, 0.0), 0.0, False),  # survived
        outcome((0.0, 25.0, 0.0), 0.0, True),  # +y has no tolerance (falls unpushed)
    ]
    assert falls_below_tolerance(tolerance, runs) == {"-x": [75.0, 100.0]}
    assert falls_below_tolerance(tolerance, []) == {}


def test_basin_perturbations_have_the_requested_size_and_stay_on_the_section() -> None:
    ctx = loop_context(LoopFiles.of(model), SMALL.observer_bandwidth, None)
    z_star = ctx.section.coords(ctx.orbit.x0)
    for mode in ("velocities", "all"):
        spec = RunSpec("basin", "state_feedback", 1, eps=1e-2, mode=mode, index=3)
        x = basin_start(ctx, spec, seed=0)
        s, _ = model.guard(ctx.orbit.domain, x)
        assert abs(s) < 1e-12  # the swing foot starts on the ground
        dz = ctx.section.coords(x) - z_star
        assert np.linalg.norm(dz) == pytest.approx(1e-2 * np.linalg.norm(z_star), rel=1e-9)
        if mode == "velocities":
            assert np.all(dz[: model.n_q - 1] == 0.0)


def test_a_slip_is_a_failure() -> None:
    slippery = RobustnessSettings(epsilons=(1e-3,), n=1, strides=2, mu=0.05)
    spec = RunSpec("basin", "state_feedback", 2, eps=1e-3, mode="velocities", index=0)
    outcome = execute(LoopFiles.of(model), slippery, spec)
    assert not outcome.survived and not outcome.converged
    assert outcome.failure is not None and outcome.failure["error"] == "ContactInfeasible"
    assert "friction exceeded" in outcome.failure["message"]


@pytest.mark.parametrize(
    ("changes", "field"),
    [({"epsilons": (0.0,)}, "epsilons"), ({"epsilons": (-1e-2,)}, "epsilons"),
     ({"n": 0}, "n"), ({"mu": float("nan")}, "mu"), ({"modes": ("some",)}, "modes"),
     ({"seed": -1}, "seed")],
)  # fmt: skip
def test_bad_settings_are_one_line(changes: dict, field: str) -> None:
    with pytest.raises(InvalidInput, match=f"robustness settings: {field}: ") as info:
        RobustnessSettings(**changes)
    assert "\n" not in str(info.value)


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize(
    ("argv", "needle"),
    [(["--eps", "0"], "argument --eps"), (["--n", "0"], "argument --n"),
     (["--design", "no/such/design.json"], "design file does not exist"),
     (["--seed", "-1"], "seed"),
     (["--no-stride-layer", "--compare-continuous"], "continuous already"),
     (["--compare-continuous"], "the design has no stride layer"),
     (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach the dask scheduler")],
)  # fmt: skip
def test_bad_input_on_the_command_line(argv: list[str], needle: str) -> None:
    before = sorted(p.name for p in Path(PACKAGE).iterdir())
    code, out, err = _cli(["robustness", "fivelink", *argv])
    assert code == EXIT_USAGE and out == ""
    lines = [ln for ln in err.splitlines() if ln.startswith("synth: error:")]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err
    assert sorted(p.name for p in Path(PACKAGE).iterdir()) == before  # nothing written


def test_json_output_is_plain(measured: dict) -> None:
    text = json.dumps(measured[1], allow_nan=False)  # no NaN or numpy scalars left
    assert json.loads(text) == measured[1]


# ---------------------------------------------------------------------- robustness.json
def _same(a: RobustnessResult, b: RobustnessResult) -> None:
    assert a.to_json() == b.to_json()
    for name in ("settings", "paper_push", "basin_runs", "push_runs", "push_map", "figures"):
        assert getattr(a, name) == getattr(b, name), name


def test_a_robustness_file_reads_back_to_the_same_result(results: dict, tmp_path: Path) -> None:
    for result in (measurement(), results[1]):
        path = write_json(tmp_path / "robustness.json", result.to_json())
        _same(load_robustness(path), result)
        # without timings: the wall times are not recorded (NaN), the rest is the same
        light = RobustnessResult.from_json(json.loads(json.dumps(result.to_json(timings=False))))
        assert light.to_json(timings=False) == result.to_json(timings=False)
        assert np.isnan(light.seconds) and np.isnan(light.paper_push.seconds)


def _broken(record: dict, change: str) -> dict:
    runs = record["runs"]
    if change == "no format":
        del record["format"]
    elif change == "survived":
        runs["basin"][0]["survived"] = "yes"
    elif change == "survival":
        record["survival"]["0.001"]["observer"] = 0.5
    elif change == "final_distance":
        runs["push_map"][0]["final_distance"] = 1.0
    elif change == "n":
        record["settings"]["n"] = 0
    elif change == "workers":
        record["settings"]["workers"] = "two"
    elif change == "paper_push":
        record["paper_push"]["peak_torque"] = 1.0
    elif change == "force":
        runs["paper_push"]["force"] = [70.0, 0.0]
    elif change == "unknown":
        record["extra"] = 1
    elif change == "lineage":
        record["lineage"]["model_hash"] = 3
    elif change == "missing run field":
        del runs["push_tolerance"][0]["max_strides"]
    return record


@pytest.mark.parametrize(
    ("change", "field"),
    [("no format", "format: format None is not 1"),
     ("survived", r"runs\.basin\[0\]\.survived: must be true or false"),
     ("survival", "survival: disagrees with the runs"),
     ("final_distance", r"runs\.push_map\[0\]\.final_distance: is not the last distance"),
     ("n", "settings: robustness settings: n: "),
     ("workers", r"settings\.workers: must be an integer"),
     ("paper_push", "paper_push: disagrees with the runs"),
     ("force", r"runs\.paper_push\.force: must be a list of 3 items"),
     ("unknown", "extra: unknown field"),
     ("lineage", r"lineage\.model_hash: must be a string"),
     ("missing run field", r"runs\.push_tolerance\[0\]\.max_strides: missing")],
)  # fmt: skip
def test_a_malformed_robustness_file_is_one_line(change: str, field: str, tmp_path: Path) -> None:
    path = tmp_path / "robustness.json"
    path.write_text(json.dumps(_broken(measurement().to_json(), change)))
    with pytest.raises(RobustnessFileError, match=f"^{re.escape(str(path))}: {field}") as info:
        load_robustness(path)
    assert "\n" not in str(info.value)
    if change == "no format":
        assert info.value.refresh == "robustness"  # the CLI names `synth robustness ...`


def test_an_unreadable_robustness_file_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "robustness.json"
    with pytest.raises(RobustnessFileError, match="robustness.json: file: cannot read"):
        load_robustness(path)
    path.write_text('{"format": 1,')
    with pytest.raises(RobustnessFileError, match="robustness.json: json: invalid JSON"):
        load_robustness(path)


def test_a_running_cluster_follows_a_new_design(tmp_path: Path) -> None:
    """Workers that stay up between two measurements run each on the design of its time.

    Two designs of one orbit (output dynamics of 50 and 200 ms) are written in turn to
    the same file, each measured on one cluster; the second must be what new workers
    measure on it.
    """
    from distributed import LocalCluster

    from modelgen.build import build
    from modelgen.runtime import GeneratedModel
    from synth.design.options import ControllerOptions
    from synth.design.results import design_path, save_result
    from synth.design.run import design
    from synth.gaits.orbit import load_orbit

    package = build("fivelink", tmp_path).package_dir
    for name in ("gait.json", "orbit.json"):
        shutil.copy(Path(PACKAGE) / name, package / name)
    copy = GeneratedModel(package)
    orbit = load_orbit(copy)
    designs = [
        design(copy, orbit, ControllerOptions(settling_time=t), None, reference=False)[0]
        for t in (0.05, 0.2)
    ]
    measured = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster:  # fmt: skip
        for result in designs:
            save_result(result, design_path(copy))
            run = measure_robustness(copy, TINY, scheduler=cluster.scheduler_address)
            measured.append(run.to_json(timings=False))
    fresh = measure_robustness(copy, TINY, workers=1).to_json(timings=False)
    first, second = measured
    assert first["lineage"]["design_hash"] != second["lineage"]["design_hash"]
    assert first["runs"] != second["runs"]  # the two designs walk differently
    assert second == fresh
