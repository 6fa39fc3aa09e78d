"""Where a generated package's compiled libraries and the files synth writes for it live.

A package in a source tree (a clone, an editable install, a ``modelgen build`` output
folder) is the project's own: its compiled libraries go to ``<package>/_build/`` and the
files synth derives for it (gait, orbit, design, robustness results) beside its sources.

An *installed* package (under the interpreter's ``site-packages``, or in any folder that
is not writable) is never written at run time. Its libraries go to the user cache,
``<cache>/hzdsynth/<name>/``, and the files synth writes for it to the user data folder,
``<data>/hzdsynth/<name>/``; a file there shadows the one the package ships. ``<cache>``
and ``<data>`` are the platform's user folders (:mod:`platformdirs`; on Linux
``$XDG_CACHE_HOME`` and ``$XDG_DATA_HOME``), or the folders named by the environment
variables :data:`CACHE_ENV` and :data:`DATA_ENV`.

Library file names carry the content hash of what determines them (and of the flags), so
one cache folder can serve several installed versions of a model.
"""

from __future__ import annotations

import functools
import os
import sysconfig
from pathlib import Path

import platformdirs

__all__ = [
    "CACHE_ENV",
    "DATA_ENV",
    "build_dir",
    "data_dir",
    "data_file",
    "is_installed",
]

#: Environment variable naming the folder for compiled libraries of installed packages.
CACHE_ENV = "HZDSYNTH_CACHE_DIR"
#: Environment variable naming the folder for files synth writes for installed packages.
DATA_ENV = "HZDSYNTH_DATA_DIR"


@functools.cache
def _install_roots() -> tuple[Path, ...]:
    """The interpreter's package folders (``purelib``, ``platlib``), resolved."""
    paths = sysconfig.get_paths()
    return tuple({Path(paths[key]).resolve() for key in ("purelib", "platlib") if key in paths})


def is_installed(package_dir: str | Path) -> bool:
    """Whether ``package_dir`` is an installed package, which synth must never write.

    True when it lies under the interpreter's ``site-packages`` or is not writable.
    """
    folder = Path(package_dir).resolve()
    if any(folder.is_relative_to(root) for root in _install_roots()):
        return True
    return folder.is_dir() and not os.access(folder, os.W_OK)


def _user_folder(env: str, default: str, name: str) -> Path:
    base = os.environ.get(env)
    root = Path(base) if base else Path(default) / "hzdsynth"
    return root / name


def build_dir(package_dir: str | Path) -> Path:
    """The folder of a package's compiled libraries (created by the compiler when needed).

    ``<package>/_build`` for a package of a source tree; the user cache
    ``<cache>/hzdsynth/<package name>`` for an installed one.
    """
    folder = Path(package_dir)
    if not is_installed(folder):
        return folder / "_build"
    return _user_folder(CACHE_ENV, platformdirs.user_cache_dir(), folder.name)


def data_dir(package_dir: str | Path) -> Path:
    """The folder synth writes a package's derived files into (not created here).

    The package itself in a source tree; the user data folder
    ``<data>/hzdsynth/<package name>`` for an installed one.
    """
    folder = Path(package_dir)
    if not is_installed(folder):
        return folder
    return _user_folder(DATA_ENV, platformdirs.user_data_dir(), folder.name)


def data_file(package_dir: str | Path, name: str) -> Path:
    """The file ``name`` of a package to read: the written one, else the shipped one.

    :func:`data_dir`'s file if it exists, else ``<package>/<name>`` (which may not exist
    either); for a package of a source tree both are the same path.
    """
    written = data_dir(package_dir) / name
    return written if written.exists() else Path(package_dir) / name
