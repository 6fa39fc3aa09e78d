"""One entry point for robot descriptions on disk: TOML, or URDF + TOML sidecar.

A TOML file with a top-level ``urdf`` key is a sidecar (:mod:`modelgen.urdf_import`);
any other TOML file is a description in the format of :mod:`modelgen.spec`. Error
messages name files by their full path.
"""

from __future__ import annotations

from pathlib import Path

from modelgen.errors import SpecError
from modelgen.spec import RobotSpec, SpecParser, read_toml
from modelgen.urdf_import import spec_from_urdf_sidecar

__all__ = ["load_spec"]


def load_spec(path: str | Path) -> RobotSpec:
    """Read and validate the robot description at ``path``.

    Args:
        path: A TOML description, or a TOML sidecar naming a URDF (relative to the
            sidecar's folder).

    Returns:
        The validated description.

    Raises:
        SpecError: One line naming the file at fault (full path), the field and the
            problem.
    """
    path = Path(path).absolute()
    source = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SpecError(source, "file", f"cannot read: {exc.strerror}") from None
    raw = read_toml(text, source)
    if "urdf" in raw:
        return spec_from_urdf_sidecar(raw, source, path.parent, text)
    return SpecParser(source).robot(raw, text)
