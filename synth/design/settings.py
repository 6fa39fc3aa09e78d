"""Design settings files: the options of ``synth design`` as data, validated.

A file holds a ``[controller]`` and an ``[observer]`` table whose keys are fields of
:class:`~synth.design.options.ControllerOptions` and
:class:`~synth.design.options.ObserverOptions`; missing keys keep their defaults::

    [controller]
    outputs = { qRHS = "qx", qRHF = "qy" }   # start: these rows of H = B^T measure torso angles
    kappa = 900.0                            # transient cap: ||A11^k|| <= 30 rate^k

    [observer]
    bandwidth = 10.0                         # rad/s of the high-gain seed

    [event]                                  # the stride-level layer (absent: none)
    beta_max = 0.05                          # rad, bound on every correction

Looked up in one order (:func:`settings_for`): ``synth design --options FILE``, else
``<spec>.design.toml`` beside a robot spec, else ``synth/design/builtin/<model>.toml``,
else the defaults. Errors are one
:class:`DesignSettingsError` line ``<file>: <table>.<field>: <problem>``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from modelgen.runtime import GeneratedModel
from synth.design.options import ControllerOptions, EventOptions, ObserverOptions
from synth.errors import InvalidInput
from synth.persistence import DataFileError, settings_file

__all__ = [
    "DesignSettingsError",
    "builtin_settings_path",
    "load_settings",
    "settings_for",
    "event_settings_for",
    "spec_settings_path",
]


class DesignSettingsError(DataFileError):
    """A design settings file is unreadable or has an invalid field (one line)."""


def builtin_settings_path(model_name: str) -> Path:
    """Where the built-in design settings of ``model_name`` would be."""
    return Path(str(resources.files("synth.design"))) / "builtin" / f"{model_name}.toml"


def _options(source: str, table: str, raw: Any, cls: type) -> Any:
    if not isinstance(raw, dict):
        raise DesignSettingsError(source, table, "must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in fields:
            raise DesignSettingsError(
                source, f"{table}.{key}", f"unknown field (have {', '.join(sorted(fields))})"
            )
        default = getattr(cls(), key)
        if key == "outputs":
            if not isinstance(value, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in value.items()
            ):
                raise DesignSettingsError(
                    source, f"{table}.{key}", "must be a table {joint = coordinate}"
                )
            value = tuple(value.items())
        elif key == "shapes":
            if not isinstance(value, list) or not all(
                isinstance(v, list) and len(v) == 2 and all(isinstance(i, int) for i in v)
                for v in value
            ):
                raise DesignSettingsError(
                    source, f"{table}.{key}", "must be a list of [a, c] integer pairs"
                )
            value = tuple((int(a), int(c)) for a, c in value)
        elif key in ("bodies", "components", "joints"):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise DesignSettingsError(source, f"{table}.{key}", "must be a list of names")
            value = tuple(value)
        elif isinstance(default, bool) or isinstance(value, bool):
            if not isinstance(value, bool) or not isinstance(default, bool):
                raise DesignSettingsError(source, f"{table}.{key}", f"must be {type(default)}")
        elif isinstance(default, int) and not isinstance(default, bool):
            if not isinstance(value, int):
                raise DesignSettingsError(source, f"{table}.{key}", "must be an integer")
            if value < 0:
                raise DesignSettingsError(source, f"{table}.{key}", f"must be >= 0, got {value}")
        elif isinstance(default, float) or default is None:
            if not isinstance(value, int | float):
                raise DesignSettingsError(source, f"{table}.{key}", "must be a number")
            value = float(value)
            if not value > 0:
                raise DesignSettingsError(source, f"{table}.{key}", f"must be > 0, got {value}")
        elif isinstance(default, str) and not isinstance(value, str):
            raise DesignSettingsError(source, f"{table}.{key}", "must be a string")
        values[key] = value
    try:
        return cls(**values)
    except InvalidInput as exc:  # a value the options refuse (e.g. an unknown method)
        raise DesignSettingsError(source, table, str(exc)) from None


def load_settings(path: str | Path) -> tuple[ControllerOptions, ObserverOptions]:
    """Read a design settings file.

    Raises:
        DesignSettingsError: Unreadable file, invalid TOML, or an invalid field.
    """
    path = Path(path)
    source = str(path.absolute())
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise DesignSettingsError(source, "file", f"cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignSettingsError(source, "file", f"invalid TOML ({exc})") from None
    unknown = set(data) - {"controller", "observer", "event"}
    if unknown:
        raise DesignSettingsError(source, sorted(unknown)[0], "unknown table")
    return (
        _options(source, "controller", data.get("controller", {}), ControllerOptions),
        _options(source, "observer", data.get("observer", {}), ObserverOptions),
    )


def _event_settings(path: Path) -> EventOptions | None:
    """The ``[event]`` table of a settings file (checked by :func:`load_settings`)."""
    load_settings(path)
    raw = tomllib.loads(path.read_text()).get("event")
    return None if raw is None else _options(str(path.absolute()), "event", raw, EventOptions)


def spec_settings_path(spec: str | Path) -> Path:
    """``robot.design.toml`` beside a spec ``robot.toml``."""
    spec = Path(spec)
    return spec.with_name(f"{spec.stem}.design.toml")


def settings_for(
    model: GeneratedModel, path: str | Path | None = None, spec: str | Path | None = None
) -> tuple[ControllerOptions, ObserverOptions]:
    """The design options of ``model``, in the order of the gait options.

    1. ``path`` (``--options FILE``), if given;
    2. ``<spec>.design.toml`` beside the robot's ``spec`` TOML, if there is one;
    3. ``synth/design/builtin/<model name>.toml``, if there is one;
    4. the defaults of :class:`ControllerOptions` and :class:`ObserverOptions`.
    """
    file = _settings_file(model, path, spec)
    return (ControllerOptions(), ObserverOptions()) if file is None else load_settings(file)


def event_settings_for(
    model: GeneratedModel, path: str | Path | None = None, spec: str | Path | None = None
) -> EventOptions | None:
    """The stride-level layer's options of ``model`` (:func:`settings_for`'s file).

    ``None`` when the file has no ``[event]`` table (or there is no file): the design
    then has no layer.
    """
    file = _settings_file(model, path, spec)
    return None if file is None else _event_settings(file)


def _settings_file(
    model: GeneratedModel, path: str | Path | None, spec: str | Path | None
) -> Path | None:
    beside = None if spec is None else spec_settings_path(spec)
    return settings_file(path, beside, builtin_settings_path(model.name))
