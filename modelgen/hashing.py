"""The two keys of a generated package: the build key and the content hash.

- The *build key* (:func:`build_key`) covers everything that could change the generated
  text: the description's text, the generator sources, the templates and the pinned
  library versions. ``modelgen build`` compares it with the one stored in ``build.json``
  of the package's build folder (:func:`modelgen.locations.build_dir`) to decide whether
  to derive again; nothing else uses it.
- The *content hash* (:func:`content_hash`) is the hash of what was generated: the
  emitted text of every file, without the stamp lines that carry the hash itself, plus
  the pinned versions. It is stamped into every file and ``model.json`` (``"hash"``), and
  it is what stored gaits and orbits (``model_hash``) and the compiled library's file name
  refer to. Editing a comment or a docstring of the generator, or a comment of the
  description, changes the build key but not the content hash, so stored results stay
  valid.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from importlib import metadata as importlib_metadata
from importlib import resources
from pathlib import Path

from modelgen.spec import RobotSpec

__all__ = [
    "GENERATOR_FILES",
    "HASH_PLACEHOLDER",
    "PINNED_PACKAGES",
    "build_key",
    "content_hash",
    "pinned_versions",
]

#: Generator sources (in ``modelgen/``) whose text may change the generated text.
GENERATOR_FILES = (
    "spec.py",
    "loader.py",
    "urdf_import.py",
    "program.py",
    "derive.py",
    "emit.py",
    "build.py",
    "hashing.py",
)
#: Libraries whose versions the generated text depends on (pinned in pyproject.toml).
PINNED_PACKAGES = ("sympy", "casadi", "jinja2")
#: Stands for the content hash while the files are rendered; it is computed from the text
#: without the lines holding this placeholder, then substituted.
HASH_PLACEHOLDER = "@" * 64


def pinned_versions() -> str:
    """``sympy=1.14.0;casadi=...;jinja2=...``: the installed pinned versions."""
    return ";".join(f"{m}={importlib_metadata.version(m)}" for m in PINNED_PACKAGES)


def build_key(spec: RobotSpec) -> str:
    """SHA-256 of the description text, generator sources, templates and pinned versions."""
    h = hashlib.sha256()
    h.update(spec.source_text.encode())
    here = Path(__file__).parent
    for name in GENERATOR_FILES:
        h.update(name.encode())
        h.update((here / name).read_bytes())
    root = Path(str(resources.files("templates")))
    for path in sorted(root.rglob("*.jinja")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    h.update(pinned_versions().encode())
    return h.hexdigest()


def content_hash(files: Mapping[str, str], stamp: str = HASH_PLACEHOLDER) -> str:
    """SHA-256 of generated files without their stamp lines, and the pinned versions.

    Args:
        files: File name -> text of one package.
        stamp: The string that marks a stamp line: :data:`HASH_PLACEHOLDER` while
            rendering, or the stamped hash when re-checking committed files (both give
            the same result).
    """
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(f"\0{name}\0".encode())
        for line in files[name].splitlines(keepends=True):
            if stamp not in line:
                h.update(line.encode())
    h.update(pinned_versions().encode())
    return h.hexdigest()
