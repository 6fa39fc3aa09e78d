"""Spec fuzzing: mutated descriptions give a valid spec or one SpecError line, nothing else.

Hypothesis mutates the parsed tables of the built-in descriptions and of the
``modelgen.spec`` docstring example (delete, retype and rename fields, perturb numbers,
break references, duplicate entries), 1 to 3 mutations per example, and validates the
result with the same parser ``modelgen build`` uses. Every outcome must be a
``RobotSpec`` or exactly one :class:`SpecError` line that names the source; any other
exception is a validator bug. Valid mutants of the two smallest models (compass and the
docstring's walker) are also derived symbolically (~0.03 s each); emitting and compiling
(~0.5 s each, ~8 min for 1,000) is left to the build tests. Derandomized, so every run
checks the same examples (about 10 s).
"""

from __future__ import annotations

import copy
import math
import tomllib
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from modelgen.build import builtin_models
from modelgen.derive import derive
from modelgen.errors import SpecError
from modelgen.spec import SpecParser
from tests.test_spec import docstring_example

#: Examples per run: the issue asks for at least 1,000.
EXAMPLES = 1000
SOURCE = "/fuzz/robot.toml"

BASES: dict[str, dict[str, Any]] = {
    name: tomllib.loads(path.read_text()) for name, path in builtin_models().items()
}
BASES["walker"] = tomllib.loads(docstring_example())
#: Valid mutants of these bases are derived too (~0.03 s each; about 30 per run).
DERIVED_BASES = ("compass", "walker")


def _walk(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path (dict keys, list indices) below ``node``, the root excluded."""
    found: list[tuple[Any, ...]] = []
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else []
    )
    for key, child in items:
        found.append((*path, key))
        found.extend(_walk(child, (*path, key)))
    return found


def _strings(node: Any) -> set[str]:
    if isinstance(node, str):
        return {node}
    children = node.values() if isinstance(node, dict) else node if isinstance(node, list) else []
    return set().union(*(_strings(c) for c in children)) if children else set()


NAMES = sorted(set().union(*(_strings(b) for b in BASES.values())))
NAMES = [n for n in NAMES if len(n) < 40] + ["", "ghost", "two words", "q1 + q1", "_x", "1a"]
FIELDS = sorted({p[-1] for b in BASES.values() for p in _walk(b) if isinstance(p[-1], str)})
FIELDS += ["urdf", "type", "Mass", "masss"]

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
scalars = st.one_of(
    st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=6),
    st.sampled_from(NAMES),
    st.just(10**400),  # a TOML integer no float can hold
)
values = st.one_of(
    scalars,
    st.lists(scalars, max_size=7),
    st.lists(finite, min_size=3, max_size=3),
    st.lists(finite, min_size=6, max_size=6),
    st.dictionaries(st.sampled_from(FIELDS), scalars, max_size=3),
    st.lists(st.dictionaries(st.sampled_from(FIELDS), scalars, max_size=3), max_size=2),
)


def _perturbed(draw: st.DrawFn, number: int | float) -> Any:
    v = float(number) if abs(number) < 1e300 else 1e300
    choice = draw(st.integers(0, 9))
    if choice < 6:
        return v * (-1.0, 0.0, 1e-300, 1e300, 1.0 + 1e-9, 10.0)[choice]
    return (math.nan, math.inf, -math.inf, int(v) if math.isfinite(v) else 0)[choice - 6]


@st.composite
def mutants(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
    """A base name and a copy of its tables with 1 to 3 mutations."""
    name = draw(st.sampled_from(sorted(BASES)))
    raw = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = _walk(raw)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent: Any = raw
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        value = parent[key]
        op = draw(st.sampled_from(["delete", "retype", "rename", "perturb", "reference", "dup"]))
        if op == "delete":
            del parent[key]
        elif op == "retype":
            parent[key] = draw(values)
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(st.sampled_from(FIELDS))] = parent.pop(key)
        elif op == "perturb" and isinstance(value, int | float) and not isinstance(value, bool):
            parent[key] = _perturbed(draw, value)
        elif op == "perturb" and isinstance(value, list) and value:
            i = draw(st.integers(0, len(value) - 1))
            if isinstance(value[i], int | float) and not isinstance(value[i], bool):
                value[i] = _perturbed(draw, value[i])
        elif op == "reference" and isinstance(value, str):
            parent[key] = draw(st.sampled_from(NAMES))
        elif op == "dup" and isinstance(value, list) and value:
            value.append(copy.deepcopy(value[draw(st.integers(0, len(value) - 1))]))
        else:
            parent[key] = draw(values)
    return name, raw


@settings(
    max_examples=EXAMPLES,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(mutants())
def test_mutated_spec_is_valid_or_one_spec_error(case: tuple[str, dict[str, Any]]) -> None:
    name, raw = case
    try:
        spec = SpecParser(SOURCE).robot(raw, "")
    except SpecError as exc:
        message = str(exc)
        assert "\n" not in message, message
        assert message.startswith(f"{SOURCE}: {exc.field}: ") and exc.problem, message
        return
    if name in DERIVED_BASES:
        derivation = derive(spec, lambda _stage: None)
        assert derivation.functions
