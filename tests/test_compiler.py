"""The compile cache: its host tuning, and its folder for an installed package.

``modelgen.compiler`` adds ``HOST_FLAGS`` (-march=native) to every library unless
``PORTABLE_ENV`` is set. The claim that this changes no rounding is checked here on a
kernel of the forms the generated code has (long products and sums that a compiler would
contract into fused multiply-adds or vectorize): a portable build, made in a subprocess
with the variable set, must give bit-identical results.

An installed package is never written: a copy of ``generated/compass`` faked as installed
(``modelgen.locations.is_installed``) compiles its model library and synth's libraries
into the user cache, and ``modelgen build`` keeps it as installed.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from modelgen import locations
from modelgen.build import build
from modelgen.compiler import C_FLAGS, PORTABLE_ENV, build_flags, cached_library, library_path
from modelgen.errors import OutputError
from modelgen.runtime import GeneratedModel

ROOT = Path(__file__).resolve().parents[1]

N = 512
KERNEL = """
void kernel(int n, const double *a, const double *b, double *out) {
  double acc = 0.0;
  for (int i = 0; i < n; ++i) {
    acc += a[i] * b[i];               /* a fused multiply-add once contracted */
    out[i] = a[i] * b[i] + acc * a[i];
  }
  for (int i = 0; i < n; ++i) out[i] = out[i] * 0.1 - b[i] * a[(i + 7) % n];
}
"""


def _evaluate(library: Path) -> list[float]:
    lib = ctypes.CDLL(str(library))
    rng = np.random.default_rng(3)
    a, b = rng.standard_normal(N), rng.standard_normal(N)
    out = np.empty(N)
    pointer = ctypes.POINTER(ctypes.c_double)
    lib.kernel.argtypes = [ctypes.c_int, pointer, pointer, pointer]
    lib.kernel(N, *(v.ctypes.data_as(pointer) for v in (a, b, out)))
    return out.tolist()


def _portable_build(directory: Path) -> tuple[Path, list[float], list[str]]:
    script = (
        "import json, sys; from pathlib import Path;"
        "from modelgen.compiler import C_FLAGS, build_flags, cached_library;"
        "from tests.test_compiler import KERNEL, _evaluate;"
        "p = cached_library(Path(sys.argv[1]), 'kernel', lambda: KERNEL, key='k');"
        "print(json.dumps([str(p), _evaluate(p), list(build_flags(C_FLAGS))]))"
    )
    env = dict(os.environ, **{PORTABLE_ENV: "1"})
    done = subprocess.run(
        [sys.executable, "-c", script, str(directory)],
        env=env, cwd=ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    path, values, flags = json.loads(done.stdout)
    return Path(path), values, flags


def test_host_tuning_keeps_the_rounding_and_names_its_own_library(tmp_path: Path) -> None:
    host = cached_library(tmp_path, "kernel", lambda: KERNEL, key="k")
    portable, portable_values, portable_flags = _portable_build(tmp_path)
    assert portable_flags == list(C_FLAGS)
    assert _evaluate(host) == portable_values  # bit for bit
    if build_flags(C_FLAGS) != C_FLAGS:  # the compiler took the host flags
        assert host != portable  # a portable folder never loads the tuned library


@pytest.fixture
def installed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A ``generated/`` folder holding a copy of compass, taken for an installed one.

    The user cache is ``tmp_path/cache`` (:data:`modelgen.locations.CACHE_ENV`).
    """
    folder = tmp_path / "site-packages" / "generated"
    shutil.copytree(
        ROOT / "generated" / "compass",
        folder / "compass",
        ignore=shutil.ignore_patterns("_build", "__pycache__"),
    )

    def is_installed(package_dir: str | Path) -> bool:
        return Path(package_dir).resolve().is_relative_to(folder.resolve())

    monkeypatch.setattr(locations, "is_installed", is_installed)
    monkeypatch.setenv(locations.CACHE_ENV, str(tmp_path / "cache"))
    return folder


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file and folder under ``folder``: relative path -> (size, mtime in ns)."""
    return {
        p.relative_to(folder).as_posix(): (p.lstat().st_size, p.lstat().st_mtime_ns)
        for p in folder.rglob("*")
    }


def test_an_installed_package_compiles_into_the_user_cache(installed: Path, tmp_path: Path) -> None:
    from generated.compass import model as source_tree_model

    package = installed / "compass"
    before = _files(installed)
    model = GeneratedModel(package)
    q = np.array([0.1, -0.2])
    mass = model.M("stance", q)  # compiles the model library on first use
    kernel = cached_library(package, "kernel", lambda: KERNEL, key="k")
    cache = tmp_path / "cache" / "compass"
    assert model.library.parent == cache and model.library.is_file()
    assert kernel.parent == cache and kernel.is_file()
    assert _files(installed) == before
    assert np.array_equal(mass, source_tree_model.M("stance", q))  # the same library text


def test_modelgen_build_keeps_an_installed_package_as_installed(
    installed: Path, tmp_path: Path
) -> None:
    package = installed / "compass"
    before = _files(installed)
    result = build("compass", installed)
    assert result.cached and result.package_dir == package
    assert result.digest == json.loads((package / "model.json").read_text())["hash"]
    library = library_path(package, "compass", result.digest)
    assert library.parent == tmp_path / "cache" / "compass" and library.is_file()
    with pytest.raises(OutputError, match="installed package is not rebuilt"):
        build("compass", installed, force=True)
    with pytest.raises(OutputError, match="installed package folder is not written"):
        build(str(ROOT / "examples" / "threelink.toml"), installed)
    assert _files(installed) == before
