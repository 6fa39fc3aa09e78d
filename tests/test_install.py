"""A wheel of the project, installed as a user would, runs the built-in robot end to end.

The wheel is built from the files tracked in git (copied out, so the clone stays clean)
and must ship every one of them under the project's packages: the generated models with
their stored gait, orbit and design, the templates, the built-in descriptions. Installed
into a fresh virtual environment (its dependencies resolved by pip from the wheel's
metadata), its console scripts run from a folder outside the clone: ``synth run biped3d``
and ``modelgen build`` of a robot description both exit 0, the compiled libraries land
in the user cache (``$XDG_CACHE_HOME/hzdsynth/<model>``), and no file of the
environment's ``site-packages`` is created, removed or changed at run time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The folders of the project's packages: every tracked file under them ships.
PACKAGES = ("modelgen", "synth", "generated", "templates")
#: Environment variables that would make the installed scripts import the clone's code or
#: use the clone's folders instead of the installed package's.
SCRUBBED = ("PYTHONPATH", "PYTHONHOME", "HZDSYNTH_CACHE_DIR", "HZDSYNTH_DATA_DIR")


def _tracked(*folders: str) -> list[str]:
    done = subprocess.run(
        ["git", "ls-files", "-z", "--", *folders],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    return sorted(name for name in done.stdout.split("\0") if name)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel built from a copy of the tracked files."""
    work = tmp_path_factory.mktemp("wheel")
    source = work / "source"
    for name in _tracked():
        target = source / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)
    _run(dict(os.environ), work, sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
         "-w", work, source)  # fmt: skip
    (built,) = work.glob("hzdsynth-*.whl")
    return built


def test_the_wheel_ships_every_tracked_file_of_the_packages(wheel: Path) -> None:
    with zipfile.ZipFile(wheel) as archive:
        shipped = {n for n in archive.namelist() if ".dist-info/" not in n}
    assert shipped == set(_tracked(*PACKAGES))


@pytest.fixture
def environment(tmp_path: Path, wheel: Path) -> Iterator[Path]:
    """A fresh virtual environment with the wheel installed; removed afterwards."""
    folder = tmp_path / "venv"
    venv.create(folder, with_pip=True)
    try:
        _run(dict(os.environ), tmp_path, folder / "bin" / "python", "-m", "pip", "install",
             "-q", wheel)  # fmt: skip
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)  # about a gigabyte of dependencies


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file and folder under ``folder``: relative path -> (size, mtime in ns)."""
    out = {}
    for path in folder.rglob("*"):
        info = path.lstat()
        out[path.relative_to(folder).as_posix()] = (info.st_size, info.st_mtime_ns)
    return out


def _run(env: dict[str, str], cwd: Path, *command: str | Path) -> str:
    done = subprocess.run(
        [str(c) for c in command], cwd=cwd, env=env, capture_output=True, text=True,
        check=False,
    )  # fmt: skip
    assert done.returncode == 0, f"{command} exited {done.returncode}:\n{done.stderr[-3000:]}"
    return done.stdout


def test_the_installed_wheel_runs_the_builtin_robot_and_a_user_spec(
    environment: Path, tmp_path: Path
) -> None:
    python, scripts = environment / "bin" / "python", environment / "bin"
    purelib = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = Path(_run(dict(os.environ), tmp_path, python, "-c", purelib).strip())
    user = tmp_path / "user"
    env = {k: v for k, v in os.environ.items() if k not in SCRUBBED}
    env.update(
        HOME=str(user),
        XDG_CACHE_HOME=str(user / "cache"),
        XDG_DATA_HOME=str(user / "data"),
        XDG_CONFIG_HOME=str(user / "config"),
        MPLCONFIGDIR=str(user / "matplotlib"),
    )
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy2(ROOT / "examples" / "threelink.toml", work / "threelink.toml")

    modules = ("modelgen", "synth", "generated.biped3d")
    files = f"import importlib; print(*(importlib.import_module(m).__file__ for m in {modules}))"
    where = _run(env, work, python, "-c", files).split()
    assert all(Path(p).is_relative_to(site) for p in where), where
    before = _snapshot(site)

    _run(env, work, scripts / "synth", "run", "biped3d", "--no-figures")
    _run(env, work, scripts / "modelgen", "build", "threelink.toml")
    _run(env, work, scripts / "modelgen", "build", "biped3d")  # the installed build, as is

    assert _snapshot(site) == before
    assert list((user / "cache" / "hzdsynth" / "biped3d").glob("libbiped3d-*.so"))
    assert (work / "results" / "biped3d" / "result.json").is_file()
    assert list((work / "build" / "threelink" / "_build").glob("libthreelink-*.so"))
