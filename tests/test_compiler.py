"""The compile cache's host tuning: the same rounding as a portable build, its own name.

``modelgen.compiler`` adds ``HOST_FLAGS`` (-march=native) to every library unless
``PORTABLE_ENV`` is set. The claim that this changes no rounding is checked here on a
kernel of the forms the generated code has (long products and sums that a compiler would
contract into fused multiply-adds or vectorize): a portable build, made in a subprocess
with the variable set, must give bit-identical results.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from modelgen.compiler import C_FLAGS, PORTABLE_ENV, build_flags, cached_library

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
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-c", script, str(directory)],
        env=env, cwd=root, capture_output=True, text=True, check=True,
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
