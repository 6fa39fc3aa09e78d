"""The one record reader: annotations, one-line errors, and files that read back the same.

The orbit's round trip is in ``test_orbit.py``, the robustness measurement's in
``test_robustness.py``; here the reader itself, the stored gait and design, and the
record of ``synth run`` (``result.json``).
"""

from __future__ import annotations

import enum
import importlib
import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pytest

from synth.design.results import load_result, save_result
from synth.experiments.run_record import (
    GaitSummary,
    InitialSpectra,
    OrbitSummary,
    RecordedSettings,
    RunFileError,
    RunRecord,
    StageTime,
    load_run,
    save_run,
)
from synth.gaits.gait import Gait, gait_path
from synth.persistence import (
    NON_EMPTY,
    DataFileError,
    Finite,
    Matrix,
    Vector,
    file_fields,
    plain,
    read_record,
    read_value,
)


# ---------------------------------------------------------------------- the reader
@dataclass(frozen=True)
class _Inner:
    name: Annotated[str, NON_EMPTY]
    value: Finite | None = None


@dataclass(frozen=True, eq=False)
class _Record:
    kind: Literal["a", "b"]
    count: int
    flag: bool
    pair: tuple[float, float]
    values: tuple[float, ...]
    table: dict[str, list[int]]
    inner: _Inner
    inners: list[_Inner]
    x: Vector
    A: Matrix
    anything: Any = None


#: A good object of :class:`_Record`.
GOOD: dict[str, Any] = {
    "kind": "a", "count": 3, "flag": False, "pair": [1, 2.5], "values": [0.5],
    "table": {"k": [1, 2]}, "inner": {"name": "n"}, "inners": [{"name": "m", "value": 1.5}],
    "x": [1.0, 2.0], "A": [[1.0, 0.0], [0.0, 1.0]], "anything": {"free": [None]},
}  # fmt: skip


def test_a_record_is_read_by_its_annotations() -> None:
    record = read_record(_Record, GOOD, "f.json")
    assert record.pair == (1, 2.5) and isinstance(record.pair, tuple)
    assert type(record.pair[0]) is int  # numbers as written: read and written back the same
    assert record.values == (0.5,) and record.table == {"k": [1, 2]}
    assert record.inner == _Inner("n") and record.inners == [_Inner("m", 1.5)]
    assert record.x.dtype == np.float64 and record.A.shape == (2, 2)
    assert record.anything == {"free": [None]}
    without_default = {k: v for k, v in GOOD.items() if k != "anything"}
    assert read_record(_Record, without_default, "f.json").anything is None


@pytest.mark.parametrize(
    ("change", "where", "problem"),
    [({"kind": "c"}, "kind", "must be 'a' or 'b', got 'c'"),
     ({"count": True}, "count", "must be an integer"),
     ({"count": 1.0}, "count", "must be an integer"),
     ({"flag": 0}, "flag", "must be true or false"),
     ({"pair": [1.0]}, "pair", "must be a list of 2 items"),
     ({"values": [0.5, "x"]}, r"values\[1\]", "must be a number"),
     ({"table": {"k": [1, 2.0]}}, r"table\.k\[1\]", "must be an integer"),
     ({"inner": {"name": ""}}, r"inner\.name", "must not be empty"),
     ({"inner": {"name": "n", "value": float("inf")}}, r"inner\.value", "must be a finite"),
     ({"inner": {"name": "n", "extra": 1}}, r"inner\.extra", "unknown field"),
     ({"inners": [{"value": 1.0}]}, r"inners\[0\]\.name", "missing"),
     ({"inners": {}}, "inners", "must be a list"),
     ({"x": [[1.0]]}, "x", "must be a non-empty list of numbers"),
     ({"x": "1.0"}, "x", "must be a .nested. list of numbers"),
     ({"A": [[1.0, 2.0], [3.0]]}, "A", "must be a .nested. list of numbers"),
     ({"A": [[1.0, None]]}, "A", "contains a non-finite number"),
     ({"surprise": 1}, "surprise", "unknown field")],
)  # fmt: skip
def test_a_malformed_field_is_one_line_naming_it(change: dict, where: str, problem: str) -> None:
    with pytest.raises(DataFileError, match=f"^f.json: {where}: {problem}") as info:
        read_record(_Record, {**GOOD, **change}, "f.json")
    assert "\n" not in str(info.value)


def test_a_missing_field_without_default_and_a_non_object_are_refused() -> None:
    with pytest.raises(DataFileError, match="^f.json: count: missing"):
        read_record(_Record, {k: v for k, v in GOOD.items() if k != "count"}, "f.json")
    with pytest.raises(DataFileError, match="^f.json: top level: must be a JSON object"):
        read_record(_Record, [GOOD], "f.json")
    with pytest.raises(DataFileError, match="^f.json: format: format 2 is not 1"):
        file_fields({"format": 2}, "f.json", (1,))
    with pytest.raises(DataFileError, match="^f.json: format: format True is not 1"):
        file_fields({"format": True}, "f.json", (1,))


@dataclass(frozen=True)
class _Checked:
    size: int

    def __post_init__(self) -> None:
        if self.size < 0:
            raise ValueError(f"size must be >= 0, got {self.size}")


class _Method(enum.Enum):
    BMI = "bmi"
    BFGS = "bfgs"


@dataclass(frozen=True)
class _Grown:
    """A record that got fields after files of it were written."""

    size: int
    method: Literal["bmi", "bfgs"] = "bmi"
    engine: _Method = _Method.BMI
    notes: dict[str, Any] = field(default_factory=dict)


def test_a_field_added_with_a_default_reads_older_files() -> None:
    assert read_record(_Grown, {"size": 1}, "f.json") == _Grown(1, "bmi", _Method.BMI, {})
    grown = _Grown(2, "bfgs", _Method.BFGS, {"k": [1]})
    assert plain(grown) == {"size": 2, "method": "bfgs", "engine": "bfgs", "notes": {"k": [1]}}
    assert read_record(_Grown, plain(grown), "f.json") == grown
    with pytest.raises(DataFileError, match="^f.json: engine: must be 'bmi' or 'bfgs', got 'x'"):
        read_record(_Grown, {"size": 1, "engine": "x"}, "f.json")
    with pytest.raises(DataFileError, match="^f.json: checked: size must be >= 0, got -1"):
        read_value({"size": -1}, _Checked, "f.json", "checked")


def test_an_unhandled_annotation_is_the_record_types_fault() -> None:
    with pytest.raises(TypeError, match="unhandled annotation"):
        read_value(1, complex, "f.json", "z")


# ---------------------------------------------------------------------- stored files
@pytest.mark.parametrize("name", ["fivelink", "biped3d"])
def test_the_stored_gait_reads_back_to_the_same_gait(name: str, tmp_path: Path) -> None:
    model = importlib.import_module(f"generated.{name}").model
    gait = Gait.load(gait_path(model), model_hash=model.meta["hash"])
    again = Gait.load(gait.save(tmp_path / "gait.json"))
    assert (tmp_path / "gait.json").read_text() == gait_path(model).read_text()
    for key in ("t", "x", "u", "symmetry"):
        np.testing.assert_array_equal(getattr(again, key), getattr(gait, key))
    assert again.to_dict() == gait.to_dict() and again.fingerprint == gait.fingerprint


def test_the_stored_design_reads_back_to_the_same_result(tmp_path: Path) -> None:
    model = importlib.import_module("generated.biped3d").model
    stored = model.package_dir / "design.json"
    result = load_result(stored)
    written = save_result(result, tmp_path / "design.json")
    again = load_result(written)
    assert json.dumps(again.to_json()) == json.dumps(result.to_json())  # NaN is not == NaN
    assert save_result(again, tmp_path / "again.json").read_text() == written.read_text()


# ---------------------------------------------------------------------- result.json
def _run_record() -> RunRecord:
    """A record as ``synth run`` writes it, numbers made up (no run needed)."""
    walk = {"survived": False, "steps": 3, "final_distance": 0.5, "final_estimation_error": None,
            "failure": {"step": 4, "error": "ContactInfeasible"}, "physical": {}}  # fmt: skip
    return RunRecord(
        model="fivelink", lineage={"model_hash": "a" * 64, "orbit_hash": "b" * 64,
                                   "design_hash": ""},
        spec=None, settings=RecordedSettings(steps=3, mu=0.6, redesign=False),
        gait=GaitSummary(speed=0.5, step_time=0.4, cmt=0.12),
        orbit=OrbitSummary(periodicity_error=1e-10, invariance_error=2e-11),
        spectra=InitialSpectra(A11_xi0_per_stride=4.0, A11_xi0_per_step=2.0),
        source="xi0 (no design file)", controller=None, observer=None,
        observer_source="40 rad/s high-gain seed on torso (the design holds no observer)",
        experiments={"velocity_error": walk}, robustness=None, figures={"fig2_phase": "a.png"},
        figures_skipped={"fig3_phase": "walk push fell before completing a step"},
        paper={"controller_rho_per_step": {"initial": 4.0307, "final": 0.7621},
               "observer_rho_per_step": {"initial": 26.8856, "final": 0.0053},
               "push": {"force_N": 70.0, "step": 5, "fraction_of_step": 0.2}},
        stages={"model": StageTime(0.1, True), "gait": StageTime(0.2, True)},
    )  # fmt: skip


def test_a_run_record_reads_back_to_the_same_record(tmp_path: Path) -> None:
    record = _run_record()
    path = save_run(record, tmp_path)
    assert load_run(path) == record and load_run(tmp_path) == record
    assert json.loads(path.read_text())["format"] == 1
    report = (tmp_path / "report.md").read_text()
    assert report.startswith("# synth run fivelink") and "Observer: 40 rad/s" in report
    assert "| velocity_error | no (fell in step 4: ContactInfeasible) | 3 |" in report
    light = replace(record, observer_source=None)
    assert load_run(save_run(light, tmp_path)).observer_source is None
    # xi0's fall is labelled expected while xi0 is unstable (rho 2.0 per step), not after
    xi0 = replace(record, experiments={"initial_controller": record.experiments["velocity_error"]})
    save_run(xi0, tmp_path)
    expected = "no (fell in step 4: ContactInfeasible; expected: rho(A11) at xi0 2 per step)"
    assert f"| initial_controller | {expected} |" in (tmp_path / "report.md").read_text()
    stable = replace(xi0, spectra=InitialSpectra(A11_xi0_per_stride=0.25, A11_xi0_per_step=0.5))
    save_run(stable, tmp_path)
    assert "| no (fell in step 4: ContactInfeasible) |" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize(
    ("change", "field"),
    [(lambda r: r.pop("format"), "format: format None is not 1"),
     (lambda r: r.pop("lineage"), "lineage: missing"),
     (lambda r: r["settings"].update(steps=2.5), r"settings\.steps: must be an integer"),
     (lambda r: r["stages"]["gait"].update(seconds="fast"), r"stages\.gait\.seconds: must be"),
     (lambda r: r["spectra"].update(rho=1.0), r"spectra\.rho: unknown field"),
     (lambda r: r.update(controller=[]), "controller: must be a JSON object"),
     (lambda r: r["experiments"].update(push=None), r"experiments\.push: must be a JSON")],
)  # fmt: skip
def test_a_malformed_result_file_is_one_line(change: Any, field: str, tmp_path: Path) -> None:
    path = save_run(_run_record(), tmp_path)
    record = json.loads(path.read_text())
    change(record)
    path.write_text(json.dumps(record))
    with pytest.raises(RunFileError, match=f"^{re.escape(str(path))}: {field}") as info:
        load_run(path)
    assert "\n" not in str(info.value)
    path.write_text("{")
    with pytest.raises(RunFileError, match="json: invalid JSON"):
        load_run(tmp_path)
