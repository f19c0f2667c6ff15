"""The wheel holds every subpackage; a bare install (no extras) imports and steps the env.

The bare install takes the lock's versions, so that a new release cannot turn this commit's suite red. With
``SB3_DEMADDPG_UNLOCKED=1`` (``make check-unlocked``) it takes the newest releases setup.cfg's ranges allow, as a
user's ``pip install .`` does.
"""

import json
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements-lock.txt"
UNLOCKED = os.environ.get("SB3_DEMADDPG_UNLOCKED") == "1"


def _source_packages() -> set[str]:
    packages = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "sb3_demaddpg").rglob("__init__.py")}
    env_root = ROOT / "envs"
    packages |= {".".join(p.parent.relative_to(env_root).parts) for p in (env_root / "uav_cluster").rglob("__init__.py")}
    return packages


# What a build reads: a build of the checkout itself writes build/ and *.egg-info there, which two xdist workers
# building at once would share
BUILD_INPUTS = ("setup.cfg", "pyproject.toml", "README.md", "sb3_demaddpg", "envs")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    source = tmp_path_factory.mktemp("source")
    for name in BUILD_INPUTS:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(ROOT / name, source / name)
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--outdir", str(out), str(source)], check=True, capture_output=True
    )
    (path,) = out.glob("*.whl")
    return path


def test_wheel_holds_every_subpackage(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    in_wheel = {name.rsplit("/", 1)[0].replace("/", ".") for name in names if name.endswith("/__init__.py")}
    expected = _source_packages()
    assert {"sb3_demaddpg", "uav_cluster"} <= expected
    assert expected <= in_wheel, f"missing from the wheel: {sorted(expected - in_wheel)}"
    assert not any(name.startswith("envs/") for name in names)  # the env package installs as uav_cluster
    assert "uav_cluster/py.typed" in names and "sb3_demaddpg/py.typed" in names
    assert "sb3_demaddpg/pettingzoo/teams.yml" in names  # the MPE2 team tables, which the PettingZoo ids read


# Imports every module of the unpacked wheel in a fresh process, the wheel first on the path (so that no module
# comes from the checkout's editable install), with the development venv's packages for the optional imports
_IMPORT_ALL = """
import importlib, json, sys
root = sys.argv[1]
names = json.loads(sys.argv[2])
for name in names:
    module = importlib.import_module(name)
    assert module.__file__.startswith(root), (name, module.__file__)
import sb3_demaddpg.pettingzoo.teams as teams
assert str(teams.TEAMS_FILE).startswith(root) and teams.TEAMS_FILE.is_file()
print(len(names))
"""


def test_every_module_of_the_wheel_imports_from_it(wheel: Path, tmp_path: Path) -> None:
    zipfile.ZipFile(wheel).extractall(tmp_path / "site")
    names = sorted(
        name.removesuffix(".py").removesuffix("/__init__").replace("/", ".")
        for name in zipfile.ZipFile(wheel).namelist()
        if name.endswith(".py") and not name.endswith("__main__.py")
    )
    assert {"sb3_demaddpg.experiments.suites.suite", "sb3_demaddpg.pettingzoo.ids", "uav_cluster.sim"} <= set(names)
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    done = subprocess.run(
        [sys.executable, "-c", _IMPORT_ALL, str(tmp_path / "site"), json.dumps(names)],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert int(done.stdout.split()[-1]) == len(names)


def test_bare_install_imports_and_steps(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "venv"
    venv.create(target, with_pip=True)
    python = target / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k != "PIP_CONSTRAINT"}
    locked = [] if UNLOCKED else ["--constraint", str(LOCK)]
    subprocess.run([str(python), "-m", "pip", "install", "-q", *locked, "torch==2.13.0"], check=True, env=env)
    subprocess.run([str(python), "-m", "pip", "install", "-q", *locked, str(wheel)], check=True, env=env)
    script = (
        "import gymnasium as gym, numpy as np, tqdm, rich, tensorboard\n"
        "import sb3_demaddpg\n"
        "from sb3_demaddpg import make_cluster_vec_env\n"
        "env = gym.make('UAVCluster-v0', n_uavs=10)\n"
        "obs, _ = env.reset(seed=0)\n"
        "obs, reward, *_ = env.step(env.action_space.sample())\n"
        "vec = make_cluster_vec_env(4, seed=0)\n"
        "vec.reset(); vec.step(np.zeros((4, 8), dtype=np.int64))\n"
        "print(obs.shape, np.isfinite(reward), sb3_demaddpg.__version__)\n"
    )
    out = subprocess.run([str(python), "-c", script], check=True, capture_output=True, text=True, cwd=tmp_path)
    assert out.stdout.split()[:3] == ["(10,", "3)", "True"]
