"""Data files: atomic writes, deterministic JSON text and one-line errors naming the field.

Every file synth writes (gait, orbit, design results, robustness results) goes through
:func:`write_json` (atomic, :func:`modelgen.files.write_text_atomic`), so a reader never
sees a half-written file and a failure leaves the previous file intact; every file it
reads goes through :func:`read_json` and the field readers, so a malformed file is one
:class:`DataFileError` line ``<file>: <field>: <problem>``.

Written files get the user's normal permissions (``0666`` masked by the umask).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.files import write_text_atomic
from synth.errors import SynthError

__all__ = [
    "DataFileError",
    "dumps",
    "finite_or_none",
    "matrix_field",
    "plain",
    "read_json",
    "record_hash",
    "scalar_field",
    "settings_file",
    "write_json",
]


class DataFileError(SynthError, ValueError):
    """A synth data file (gait, orbit, design, options) is at fault: ``<file>: <field>: <problem>``.

    One line; ``source``, ``field`` and ``problem`` are kept for callers. ``refresh``
    names the ``synth`` subcommand that recomputes the file (a stale file: made for
    another model build or from another upstream file); the CLI completes it into the
    command line to run.
    """

    def __init__(self, source: str, field: str, problem: str, refresh: str | None = None) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        self.refresh = refresh
        super().__init__(f"{source}: {field}: {problem}")


def settings_file(path: str | Path | None, beside_spec: Path | None, builtin: Path) -> Path | None:
    """The settings file of a model, in synth's one lookup order.

    ``path`` (``--options FILE``) if given; else ``beside_spec`` (``<spec>.<kind>.toml``
    of a robot spec, ``None`` for a built-in model) if it exists; else ``builtin`` (the
    shipped file of the model's name) if it exists; else ``None`` (the defaults).
    """
    if path is not None:
        return Path(path)
    found = [p for p in (beside_spec, builtin) if p is not None and p.is_file()]
    return found[0] if found else None


def record_hash(record: Any) -> str:
    """SHA-256 of a JSON record with sorted keys: what a derived file records of its input."""
    return hashlib.sha256(json.dumps(plain(record), sort_keys=True).encode()).hexdigest()


def write_json(path: str | Path, record: Any) -> Path:
    """Write ``record`` as deterministic JSON text (:func:`dumps`), atomically."""
    return write_text_atomic(Path(path), dumps(plain(record)) + "\n")


def read_json(path: str | Path, error: type[DataFileError] = DataFileError) -> Any:
    """Parse the JSON file ``path``; unreadable or invalid text raises one ``error`` line."""
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise error(source, "file", f"cannot read ({exc.strerror})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(source, "json", f"invalid JSON at line {exc.lineno}: {exc.msg}") from None


def scalar_field(
    source: str, key: str, value: Any, error: type[DataFileError] = DataFileError
) -> float:
    """``value`` as a finite float, else one ``error`` line naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise error(source, key, f"must be a finite number, got {value!r}")
    return float(value)


def matrix_field(
    source: str, key: str, value: Any, *, ndim: int, error: type[DataFileError] = DataFileError
) -> np.ndarray:
    """``value`` as a non-empty finite float array of ``ndim`` dimensions, else one line."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise error(source, key, "must be a (nested) list of numbers") from None
    if arr.ndim != ndim or arr.size == 0:
        kind = "list" if ndim == 1 else "list of equal-length rows"
        raise error(source, key, f"must be a non-empty {kind} of numbers")
    if not np.all(np.isfinite(arr)):
        raise error(source, key, "contains a non-finite number")
    return arr


def finite_or_none(value: float | None) -> float | None:
    """``value`` as a float, or ``None`` for ``None``, ``nan`` and infinities (JSON ``null``)."""
    return None if value is None or not math.isfinite(value) else float(value)


def plain(value: Any) -> Any:
    """Numpy scalars and arrays inside nested dicts, lists and tuples as plain JSON values."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _is_flat(value: Any) -> bool:
    return isinstance(value, list) and not any(isinstance(v, list | dict) for v in value)


def dumps(value: Any, indent: int = 0) -> str:
    """JSON text with dicts one key per line and flat lists (e.g. matrix rows) on one line.

    Floats are written with ``repr`` (they round-trip exactly); NaN and infinities are
    refused (``ValueError``), so every file is strict JSON.
    """
    pad = "  " * (indent + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{pad}{json.dumps(k)}: {dumps(v, indent + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + "  " * indent + "}"
    if isinstance(value, list) and value and not _is_flat(value):
        items = [pad + dumps(v, indent + 1) for v in value]
        return "[\n" + ",\n".join(items) + "\n" + "  " * indent + "]"
    return json.dumps(value, allow_nan=False)
