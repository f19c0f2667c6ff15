"""The generic algorithm package knows no env: no module of common/, maddpg/, matd3/ or demaddpg/ imports uav_cluster or the
UAV glue (sb3_demaddpg.cluster); what it logs of an env's infos is what the env declares."""

import ast
from pathlib import Path

import pytest
from joint_envs import FAST, make_gather_vec_env
from stable_baselines3.common.logger import configure

from sb3_demaddpg import MADDPG
from sb3_demaddpg.common.utils import declared_episode_flags

ROOT = Path(__file__).resolve().parents[1] / "sb3_demaddpg"
GENERIC = ("common", "maddpg", "matd3", "demaddpg")
ENV_SPECIFIC = ("uav_cluster", "sb3_demaddpg.cluster")


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module is not None and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return names


@pytest.mark.parametrize("package", GENERIC)
def test_generic_modules_import_nothing_env_specific(package: str) -> None:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files
    for path in files:
        bad = {name for name in _imports(path) if any(name == m or name.startswith(m + ".") for m in ENV_SPECIFIC)}
        assert not bad, f"{path.relative_to(ROOT.parent)} imports {sorted(bad)}"


def test_the_import_check_sees_an_env_import(tmp_path: Path) -> None:
    module = tmp_path / "m.py"
    module.write_text("import numpy\nfrom uav_cluster.sim import ClusterSim\nfrom sb3_demaddpg.cluster import EVAL_SEED\n")
    assert {"uav_cluster.sim", "sb3_demaddpg.cluster.EVAL_SEED"} <= _imports(module)


def test_episode_flags_are_logged_as_the_env_declares(tmp_path: Path) -> None:
    env = make_gather_vec_env(2)
    assert declared_episode_flags(env) == {"exceeded": "exceed_rate"}
    model = MADDPG("MlpPolicy", env, **FAST)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(400, log_interval=1)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert "rollout/exceed_rate" in header
    with pytest.raises(ValueError, match="episode_flags must be a dict of info keys to log names"):
        env.set_attr("episode_flags", ["exceeded"])
        declared_episode_flags(env)
