"""Re-importing the exported URDF (with a sidecar) reproduces the same dynamics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from modelgen.build import build
from modelgen.runtime import GeneratedModel
from modelgen.spec import RobotSpec
from modelgen.urdf_export import export_urdf
from tests.conftest import random_states
from tests.tolerances import ROUNDTRIP_RTOL


def _toml_value(value: object) -> str:
    return json.dumps(value)  # strings, numbers and lists of them are valid TOML this way


def _sidecar(spec: RobotSpec, urdf_name: str) -> str:
    lines = [f"urdf = {_toml_value(urdf_name)}", "[model]"]
    model = {
        "name": spec.name + "_reimported",
        "dimension": spec.dimension,
        "gravity": spec.gravity,
        "slope": spec.slope,
        "coordinates": list(spec.coordinates),
        "actuated": list(spec.actuated),
    }
    lines += [f"{k} = {_toml_value(v)}" for k, v in model.items()]
    if spec.symmetry is not None:
        lines.append("[symmetry]")
        lines += [
            f"{c} = {_toml_value(_row_text(row, spec.coordinates))}"
            for c, row in zip(spec.coordinates, spec.symmetry, strict=True)
        ]
    for d in spec.domains:
        lines.append("[[domains]]")
        for key in ("name", "stance", "swing", "hip", "next"):
            lines.append(f"{key} = {_toml_value(getattr(d, key))}")
        lines.append("[domains.relabel]")
        lines += [
            f"{c} = {_toml_value(_row_text(row, spec.coordinates))}"
            for c, row in zip(spec.coordinates, d.relabel, strict=True)
        ]
    return "\n".join(lines) + "\n"


def _row_text(row: tuple[float, ...], names: tuple[str, ...]) -> str:
    return " + ".join(f"({c!r})*{n}" for c, n in zip(row, names, strict=True) if c != 0)


def test_reimported_urdf_gives_same_dynamics(
    model: GeneratedModel, spec: RobotSpec, tmp_path: Path
) -> None:
    (tmp_path / "robot.urdf").write_text(export_urdf(spec))
    sidecar = tmp_path / "robot.toml"
    sidecar.write_text(_sidecar(spec, "robot.urdf"))
    result = build(str(sidecar), out_dir=tmp_path / "out")
    again = GeneratedModel(result.package_dir)
    assert again.coordinates == model.coordinates
    for q, dq in random_states(model.n_q, 20):
        dqe = np.concatenate([np.ones(model.n_t), dq])
        assert_allclose(again.M_e(q), model.M_e(q), rtol=ROUNDTRIP_RTOL, atol=1e-14)
        assert_allclose(again.h_e(q, dqe), model.h_e(q, dqe), rtol=ROUNDTRIP_RTOL, atol=1e-12)
        for domain in model.domains:
            assert_allclose(again.M(domain, q), model.M(domain, q), rtol=ROUNDTRIP_RTOL, atol=1e-14)
            assert_allclose(
                again.h(domain, q, dq), model.h(domain, q, dq), rtol=ROUNDTRIP_RTOL, atol=1e-12
            )
