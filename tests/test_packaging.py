"""The wheel is a working install: every subpackage and the MJCF models ship inside it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_subpackage() -> None:
    tomllib = pytest.importorskip("tomllib")
    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    on_disk = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "dronenav_mj").rglob("__init__.py")
    }
    assert listed == on_disk | {"dronenav_mj.models"}


def test_wheel_installs_and_flies(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__")
    for name in ("dronenav_mj", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    wheels = tmp_path / "wheels"
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(src)],
        check=True,
        cwd=tmp_path,
    )
    site = tmp_path / "site"
    (wheel,) = wheels.glob("dronenav_mj-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True)
    shutil.rmtree(src)

    probe = (
        "import dronenav_mj, gymnasium as gym\n"
        "from dronenav_mj.sim.scene import MODELS_DIR\n"
        "env = gym.make('DroneNav/Quad-v0', map='physics5')\n"
        "env.reset(seed=0)\n"
        "env.step(0)\n"
        "print(dronenav_mj.__file__)\n"
        "print(MODELS_DIR)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    package, models = out.stdout.split()
    assert Path(package).is_relative_to(site)
    assert Path(models) == site / "dronenav_mj" / "models"
