"""Data files: atomic writes, deterministic JSON text and one record reader.

Every file synth writes (gait, orbit, design results, robustness results, run records)
goes through :func:`write_json` (atomic, :func:`modelgen.files.write_text_atomic`), so a
reader never sees a half-written file and a failure leaves the previous file intact.
Every file it reads goes through :func:`read_json`, :func:`file_fields` (the ``format``
key) and :func:`read_record`, which builds a dataclass from its JSON object by the
fields' annotations, so a malformed file is one :class:`DataFileError` line
``<file>: <field>: <problem>`` and a record type describes its file by its fields alone.

Written files get the user's normal permissions (``0666`` masked by the umask).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import (
    Annotated,
    Any,
    Literal,
    TypeVar,
    Union,
    get_args,
    get_origin,
    get_type_hints,
)

import numpy as np

from modelgen.files import write_text_atomic
from modelgen.locations import data_dir, data_file
from synth.errors import SynthError

__all__ = [
    "FINITE",
    "NON_EMPTY",
    "DataFileError",
    "Finite",
    "FloatArray",
    "Matrix",
    "Rule",
    "Vector",
    "dumps",
    "file_fields",
    "finite_or_none",
    "model_file",
    "plain",
    "read_json",
    "read_record",
    "read_value",
    "record_hash",
    "settings_file",
    "write_json",
]

Record = TypeVar("Record")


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


def model_file(package_dir: str | Path, name: str, *, write: bool = False) -> Path:
    """The file ``name`` that synth keeps for the generated package at ``package_dir``.

    Reading: :func:`modelgen.locations.data_file` (the file synth wrote, else the one
    the package ships). Writing (``write``): in :func:`modelgen.locations.data_dir`,
    created here; an installed package is never written, its files go to the user data
    folder.
    """
    if not write:
        return data_file(package_dir, name)
    folder = data_dir(package_dir)
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name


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


def file_fields(
    record: Any,
    source: str,
    formats: tuple[int, ...],
    error: type[DataFileError] = DataFileError,
    refresh: str | None = None,
) -> dict[str, Any]:
    """The fields of a file's JSON object after its ``"format"`` key, one of ``formats``.

    ``formats`` are the layouts this synth reads, the last one the layout it writes; a
    file of any other (older or newer) layout is refused, ``refresh`` naming the
    ``synth`` subcommand that writes it again.
    """
    if not isinstance(record, dict):
        raise error(source, "top level", "must be a JSON object")
    fields = dict(record)
    version = fields.pop("format", None)
    if isinstance(version, bool) or version not in formats:
        raise error(
            source,
            "format",
            f"format {version!r} is not {formats[-1]} (made by another version of synth)",
            refresh=refresh,
        )
    return fields


@dataclass(frozen=True)
class Rule:
    """A condition on a field's value beyond its type: ``Annotated[tp, Rule(...)]``.

    Attributes:
        holds: True for an acceptable value (of the annotated type).
        problem: What a refused value must be, e.g. ``"must be a finite number"``.
    """

    holds: Callable[[Any], bool]
    problem: str


@dataclass(frozen=True)
class FloatArray:
    """``Annotated[np.ndarray, FloatArray(ndim)]``: a non-empty finite float array.

    Read from nested lists of numbers (``ndim`` levels, rows of equal length) into a
    ``float64`` array; written back by :func:`plain` as the same lists.
    """

    ndim: int


#: A finite number (JSON has no NaN, but Python's parser reads the ``NaN`` literal).
FINITE = Rule(math.isfinite, "must be a finite number")
#: A non-empty string or list.
NON_EMPTY = Rule(lambda v: len(v) > 0, "must not be empty")
#: A field holding a finite number.
Finite = Annotated[float, FINITE]
#: A field holding a non-empty finite ``(n,)`` float array.
Vector = Annotated[np.ndarray, FloatArray(1)]
#: A field holding a non-empty finite ``(m, n)`` float array.
Matrix = Annotated[np.ndarray, FloatArray(2)]


def _at(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The resolved field annotations of ``cls`` (with ``Annotated`` extras)."""
    return get_type_hints(cls, include_extras=True)


def read_record(
    cls: type[Record],
    raw: Any,
    source: str,
    where: str = "",
    error: type[DataFileError] = DataFileError,
) -> Record:
    """The dataclass ``cls`` from the JSON object ``raw``, each field read by its annotation.

    The one reader of synth's files: a record type describes its file by its fields
    (:func:`read_value` lists the annotations understood). A key the class has no field
    for is refused; a missing key takes the field's default (a field is added to a
    record with the default that keeps the earlier behaviour) and is refused if there
    is none. A ``ValueError`` of the class's own checks (``__post_init__``) becomes one
    ``error`` line at ``where``.

    Args:
        cls: A dataclass.
        raw: The parsed JSON value.
        source: The file (first part of every error line).
        where: The record's place in the file (``"controller"``, ``"runs.basin[3]"``);
            empty for the top level.
        error: The :class:`DataFileError` subclass raised.

    Raises:
        DataFileError: ``<source>: <where>.<field>: <problem>``, one line.
    """
    if not isinstance(raw, dict):
        raise error(source, where or "top level", "must be a JSON object")
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")  # the record type is wrong
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise error(source, _at(where, str(unknown[0])), "unknown field")
    hints = _hints(cls)
    values = {}
    for name, f in fields.items():
        if name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise error(source, _at(where, name), "missing")
            continue
        values[name] = read_value(raw[name], hints[name], source, _at(where, name), error)
    try:
        return cls(**values)
    except DataFileError:
        raise
    except ValueError as exc:
        raise error(source, where or "top level", str(exc)) from None


def read_value(
    value: Any, tp: Any, source: str, where: str, error: type[DataFileError] = DataFileError
) -> Any:
    """``value`` as the annotated type ``tp``, or one ``error`` line naming ``where``.

    Understood: ``Any`` (taken as is), ``X | None``, ``Literal[...]``, a dataclass
    (:func:`read_record`), an ``Enum`` (by its members' values), ``list[X]``,
    ``tuple[X, ...]``, ``tuple[X, Y, ...]`` (that many items), ``dict[str, X]``,
    ``float`` (an int or float, kept as it is, so a file read and written again is the
    same text), ``int``, ``bool``, ``str``, and ``Annotated[X, ...]`` with
    :class:`FloatArray` (a float array) and :class:`Rule` conditions, checked in order.
    Anything else is a ``TypeError``: the record type is wrong, not the file.
    """
    origin, args = get_origin(tp), get_args(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        base, *extras = args
        shapes = [e for e in extras if isinstance(e, FloatArray)]
        out = (
            _float_array(value, shapes[0].ndim, source, where, error)
            if shapes
            else read_value(value, base, source, where, error)
        )
        for rule in (e for e in extras if isinstance(e, Rule)):
            if not rule.holds(out):
                raise error(source, where, f"{rule.problem}, got {value!r}")
        return out
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = (a for a in args if a is not type(None))
        return read_value(value, inner, source, where, error)
    if origin is Literal:
        if not any(type(value) is type(a) and value == a for a in args):
            choices = " or ".join(repr(a) for a in args)
            raise error(source, where, f"must be {choices}, got {value!r}")
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return read_record(tp, value, source, where, error)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        members = {m.value: m for m in tp}
        if isinstance(value, bool) or value not in members:
            choices = " or ".join(repr(v) for v in members)
            raise error(source, where, f"must be {choices}, got {value!r}")
        return members[value]
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise error(source, where, "must be a list")
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise error(source, where, f"must be a list of {len(args)} items")
            item_types = args
        else:
            item_types = (args[0],) * len(value)
        items = [
            read_value(v, k, source, f"{where}[{i}]", error)
            for i, (v, k) in enumerate(zip(value, item_types, strict=True))
        ]
        return items if origin is list else tuple(items)
    if origin is dict:
        if not isinstance(value, dict):
            raise error(source, where, "must be a JSON object")
        return {k: read_value(v, args[1], source, _at(where, k), error) for k, v in value.items()}
    kinds = {float: (int, float), int: (int,), bool: (bool,), str: (str,)}
    names = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
    if tp not in kinds:
        raise TypeError(f"record field {where}: unhandled annotation {tp!r}")
    if not isinstance(value, kinds[tp]) or (tp is not bool and isinstance(value, bool)):
        raise error(source, where, f"must be {names[tp]}, got {value!r}")
    return value


def _float_array(
    value: Any, ndim: int, source: str, where: str, error: type[DataFileError]
) -> np.ndarray:
    """``value`` as a non-empty finite float array of ``ndim`` dimensions, else one line."""
    if not isinstance(value, list):
        raise error(source, where, "must be a (nested) list of numbers")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise error(source, where, "must be a (nested) list of numbers") from None
    if arr.ndim != ndim or arr.size == 0:
        kind = "list" if ndim == 1 else "list of equal-length rows"
        raise error(source, where, f"must be a non-empty {kind} of numbers")
    if not np.all(np.isfinite(arr)):
        raise error(source, where, "contains a non-finite number")
    return arr


def finite_or_none(value: float | None) -> float | None:
    """``value`` as a float, or ``None`` for ``None``, ``nan`` and infinities (JSON ``null``)."""
    return None if value is None or not math.isfinite(value) else float(value)


def plain(value: Any) -> Any:
    """Plain JSON values of nested dicts, lists, tuples, dataclasses and numpy values.

    A dataclass becomes the object of its fields in their order and an ``Enum`` member
    its value: the inverse of :func:`read_record`.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, enum.Enum):
        return plain(value.value)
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
