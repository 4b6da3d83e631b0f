"""wam installs from its wheel alone: the wheel carries every file the package reads at run time.

The default test builds the wheel and reads its file list; the slow one installs that wheel into a
fresh virtual environment and runs ``wam demo --size tiny`` from a folder outside the repository.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "src" / "wam"


def build_wheel(out: Path) -> Path:
    """The wheel of a clean copy of the sources (no build leftovers in the repository)."""
    pytest.importorskip("setuptools", reason="setuptools builds the wheel (wam[dev] installs it)")
    source = out / "source"
    source.mkdir(parents=True)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, source / name)
    shutil.copytree(REPO / "src", source / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "--disable-pip-version-check", "-w", str(out), str(source)],
                   check=True, cwd=out, env=_clean_env())
    (wheel,) = out.glob("wam-*.whl")
    return wheel


def _clean_env() -> dict[str, str]:
    # The repository's sources must not leak in through PYTHONPATH.
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


def _package_files(suffixes: tuple[str, ...] | None = None, *, exclude: tuple[str, ...] = ()) -> set[str]:
    files = set()
    for path in PACKAGE.rglob("*"):
        if not path.is_file() or "__pycache__" in path.parts or path.suffix in exclude:
            continue
        if suffixes is None or path.suffix in suffixes:
            files.add(path.relative_to(PACKAGE.parent).as_posix())
    return files


def test_wheel_carries_every_module_and_data_file(tmp_path: Path):
    wheel = build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        entry_points = next(zf.read(n).decode() for n in names if n.endswith(".dist-info/entry_points.txt"))
        metadata = next(zf.read(n).decode() for n in names if n.endswith(".dist-info/METADATA"))
    data = _package_files(exclude=(".py", ".pyc"))
    # The files wam reads through importlib.resources: the loader model and the default log profile.
    assert {"wam/geometry/loader.xml", "wam/adapters/field/default_profile.yaml"} <= data
    assert data <= names, f"package data missing from the wheel: {sorted(data - names)}"
    modules = _package_files((".py",))
    assert modules <= names, f"modules missing from the wheel: {sorted(modules - names)}"
    assert "wam = wam.cli.main:main" in entry_points
    # One zarr line per Python: 3.1 on 3.11, 3.2 and newer on 3.12.
    zarr_lines = sorted(line for line in metadata.splitlines() if line.startswith("Requires-Dist: zarr"))
    assert len(zarr_lines) == 2 and all("python_version" in line for line in zarr_lines), zarr_lines


def _site_packages(venv: Path) -> Path:
    paths = sysconfig.get_paths(vars={"base": str(venv), "platbase": str(venv)})
    return Path(paths["purelib"])


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_wheel_alone_runs_the_demo_outside_the_repository(tmp_path: Path):
    wheel = build_wheel(tmp_path / "dist")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    # wam's dependencies come from the environment running this test, appended to the new
    # environment's path by a .pth file, so wam itself can only come from the installed wheel.
    deps = [p for p in (*site.getsitepackages(), sysconfig.get_paths()["purelib"]) if Path(p).is_dir()]
    (_site_packages(venv) / "wam_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    python = venv / "bin" / "python"
    env = _clean_env()
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    "--disable-pip-version-check", str(wheel)], check=True, env=env)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = ("import wam; from wam.adapters.field.kinematics import LoaderKinematics; "
             "from wam.adapters.field.profile import load_profile; "
             "LoaderKinematics(); load_profile(); print(wam.__file__)")
    where = subprocess.run([str(python), "-c", probe], check=True, cwd=elsewhere, env=env,
                           capture_output=True, text=True).stdout.strip()
    assert Path(where).is_relative_to(venv), f"wam imported from {where}, not from the installed wheel"

    demo = subprocess.run([str(venv / "bin" / "wam"), "demo", "--size", "tiny", "--device", "cpu",
                           "--out", "demo"], cwd=elsewhere, env=env, capture_output=True, text=True)
    assert demo.returncode == 0, demo.stdout[-3000:] + demo.stderr[-3000:]
    for produced in ("minslope.zarr/zarr.json", "plan/table5.md", "tables/arch.md"):
        assert (elsewhere / "demo" / produced).exists(), produced
