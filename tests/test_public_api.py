"""``synth`` re-exports what the README and the docs pages import, lazily (test_docs.py)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import synth


@pytest.mark.parametrize("name", synth.__all__)
def test_every_public_name_is_its_modules_object(name: str) -> None:
    value = getattr(synth, name)
    home = getattr(value, "__module__", None)
    if home is None:  # a constant: it must be some synth module's public name
        return
    module = importlib.import_module(home)
    assert getattr(module, name) is value
    assert name in getattr(module, "__all__", ()), f"{home}.__all__ lacks {name}"


def test_import_synth_loads_no_numerics() -> None:
    heavy = "('casadi', 'numpy', 'cvxpy')"
    code = f"import sys, synth; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        synth.simulat  # noqa: B018
