"""The README and the docs pages point at things that exist.

Every relative link resolves to a file (and its ``#anchor`` to a heading of that file,
slugged as GitHub does), every bench command they name is a module of ``bench/``, and
every source path they cite in backquotes is a file or folder of the repository. What
their Python blocks import ``from synth`` is public.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import synth

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: The stage pages the README links to (one per stage) and their index.
STAGE_PAGES = ("model", "gait-and-orbit", "design", "robustness", "experiments")

LINK = re.compile(r"\]\(([^)\s]+)\)")
BENCH = re.compile(r"python -m bench\.([a-z_]+)")  # not the placeholder bench.NAME
#: A backquoted repository path: a top-level source folder, then a path without spaces.
SOURCE_PATH = re.compile(
    r"`((?:synth|modelgen|templates|tests|bench|notebooks|examples)/[^`\s<>*]+)`"
)


def _ids(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(ROOT)) for p in paths]


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower().replace("`", "")
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.DOTALL)
    return {_slug(m) for m in re.findall(r"^#+ (.+)$", text, flags=re.MULTILINE)}


def test_slug_matches_github() -> None:
    assert _slug("Theorem 1's Jacobian and its sensitivities") == (
        "theorem-1s-jacobian-and-its-sensitivities"
    )
    assert _slug("Models, settings and files (every `synth` command)") == (
        "models-settings-and-files-every-synth-command"
    )


def test_readme_links_every_stage_page() -> None:
    readme = (ROOT / "README.md").read_text()
    for name in (*STAGE_PAGES, "index"):
        assert f"](docs/{name}.md)" in readme, name
    index = (ROOT / "docs" / "index.md").read_text()
    for name in STAGE_PAGES:
        assert f"]({name}.md)" in index, name


@pytest.mark.parametrize("page", PAGES, ids=_ids(PAGES))
def test_relative_links_resolve(page: Path) -> None:
    broken = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target):
            continue  # an absolute URL
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            broken.append(target)
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(target)
    assert not broken, f"{page.name}: broken links {broken}"


@pytest.mark.parametrize("page", PAGES, ids=_ids(PAGES))
def test_named_bench_commands_exist(page: Path) -> None:
    missing = {
        n for n in BENCH.findall(page.read_text()) if not (ROOT / "bench" / f"{n}.py").is_file()
    }
    assert not missing, f"{page.name}: no bench module {sorted(missing)}"


@pytest.mark.parametrize("page", PAGES, ids=_ids(PAGES))
def test_cited_source_paths_exist(page: Path) -> None:
    missing = [p for p in SOURCE_PATH.findall(page.read_text()) if not (ROOT / p).exists()]
    assert not missing, f"{page.name}: no such path {missing}"


def test_documented_imports_are_public() -> None:
    names = set()
    for page in PAGES:
        for block in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.DOTALL):
            for node in ast.walk(ast.parse(block)):
                if isinstance(node, ast.ImportFrom) and node.module == "synth":
                    names |= {alias.name for alias in node.names}
    assert {"simulate", "load_orbit", "OrbitLinearization"} <= names  # the blocks were read
    assert names <= set(synth.__all__), sorted(names - set(synth.__all__))


# ---------------------------------------------------------------------- JSON keys
def documented_keys(page: str) -> set[str]:
    """The backquoted words of a docs page (``key`` and ``a``, ``b`` in ```a`, `b```)."""
    text = (ROOT / "docs" / page).read_text()
    return set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", text))


def test_result_json_keys_are_documented() -> None:
    from dataclasses import fields

    from synth.experiments.run_record import RunRecord

    keys = {"format", *(f.name for f in fields(RunRecord))}
    assert keys - documented_keys("experiments.md") == set()


def test_stride_layer_keys_are_documented() -> None:
    from generated.biped3d import model
    from synth.design.results import design_path, stored_event
    from synth.gaits.orbit import load_orbit

    layer = stored_event(load_orbit(model), design_path(model))
    assert layer is not None, "the stored biped3d design has no stride-level layer"
    assert set(layer.summary()) - documented_keys("design.md") == set()
