"""Files written through temporaries: normal permissions, and no leftovers after a kill.

Every temporary file or folder of a build is named ``.<what>-<pid>-<random>`` beside its
target, so a later build can tell a leftover of a killed process (its pid is gone) from
the work of a build running now, and remove only the former (:func:`remove_stale`).
``tempfile`` creates files ``0600`` and folders ``0700``; what is moved into place gets
the user's normal permissions instead (:func:`normal_mode`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

__all__ = [
    "normal_mode",
    "remove_stale",
    "temporary_dir",
    "temporary_file",
    "write_text_atomic",
]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def normal_mode(path: Path, *, executable: bool = False) -> None:
    """Give ``path`` the mode a plain ``open`` / ``mkdir`` would: ``0666`` / ``0777`` & ~umask.

    Folders and ``executable`` files (shared libraries) get ``0777 & ~umask``.
    """
    base = 0o777 if executable or path.is_dir() else 0o666
    os.chmod(path, base & ~_umask())


def temporary_file(folder: Path, what: str, suffix: str = "") -> Path:
    """A new empty file ``folder/.<what>-<pid>-<random><suffix>`` (closed)."""
    fd, name = tempfile.mkstemp(prefix=f".{what}-{os.getpid()}-", suffix=suffix, dir=folder)
    os.close(fd)
    return Path(name)


def temporary_dir(folder: Path, what: str) -> Path:
    """A new empty folder ``folder/.<what>-<pid>-<random>``."""
    return Path(tempfile.mkdtemp(prefix=f".{what}-{os.getpid()}-", dir=folder))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale(folder: Path, what: str) -> list[Path]:
    """Remove the temporaries ``folder/.<what>-<pid>-*`` whose process no longer runs.

    Returns:
        The paths removed.
    """
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for path in folder.glob(f".{what}-*"):
        pid_text = path.name[len(what) + 2 :].partition("-")[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it and ``os.replace``.

    A reader never sees a half-written file, a failure leaves the old file intact, and
    the file gets the user's normal permissions. Returns the path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path.parent, path.name)
    tmp = temporary_file(path.parent, path.name, ".tmp")
    try:
        tmp.write_text(text)
        normal_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
