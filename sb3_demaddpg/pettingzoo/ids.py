"""
Gymnasium ids for PettingZoo envs in the joint view, so that ``gym.make``, SB3 and rl-zoo3 build them by name.

The id of a PettingZoo env module ``<module>`` (one with a ``parallel_env(**kwargs)`` function) is
``PettingZoo/<module with "-" for ".">-v0``, e.g. ``PettingZoo/mpe2-simple_tag_v4-v0`` for ``mpe2.simple_tag_v4`` or
``PettingZoo/pettingzoo-butterfly-knights_archers_zombies_v10-v0``; no dot, so that rl-zoo3's file names of the id keep
their ``.zip``. ``gym.make`` of it builds
``PettingZooJointEnv(<module>.parallel_env(**env_kwargs), teams=..., opponents=..., agents_can_leave=...)``:

- ``teams``: each team's members (names or patterns, :mod:`sb3_demaddpg.pettingzoo.teams`); by default the shipped table of an
  MPE2 scenario (``sb3_demaddpg/pettingzoo/teams.yml``), else one team of all agents;
- ``opponents``: teams played by a fixed policy, by team name: ``"random"``, or ``{"algo": "maddpg", "path":
  "model.zip"}`` for a saved model of this package;
- ``agents_can_leave``: as ``PettingZooJointEnv``'s;
- every other keyword goes to ``parallel_env`` (``max_cycles``, ``continuous_actions``, ``N``, ...).

``import sb3_demaddpg`` registers the id of every MPE2 scenario in the team table (``mpe2`` itself is imported only
when one is made); :func:`register_pettingzoo_id` registers any other, and ``sb3-demaddpg train|enjoy --env
PettingZoo/...-v0`` does so itself.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Mapping, Sequence
from typing import Any, cast

import gymnasium as gym
import yaml

from sb3_demaddpg.pettingzoo.joint_env import Opponent, PettingZooJointEnv
from sb3_demaddpg.pettingzoo.teams import TEAMS_FILE, resolve_teams

NAMESPACE = "PettingZoo"
_ID = re.compile(rf"^{NAMESPACE}/(?P<module>[A-Za-z_]\w*(?:-[A-Za-z_]\w*)*)-v0$")
ENTRY_POINT = "sb3_demaddpg.pettingzoo.ids:make_joint_env"


def pettingzoo_id(module: str) -> str:
    """
    The Gymnasium id of a PettingZoo env module in the joint view.

    :param module: The module with ``parallel_env``, e.g. ``"mpe2.simple_tag_v4"`` (id ``PettingZoo/mpe2-simple_tag_v4-v0``)
    """
    env_id = f"{NAMESPACE}/{module.replace('.', '-')}-v0"
    if not _ID.match(env_id):
        raise ValueError(f"module must be a dotted Python module name, got {module!r}")
    return env_id


def register_pettingzoo_id(env_id: str) -> bool:
    """
    Register ``env_id`` where it is of the form ``PettingZoo/<module, "-" for ".">-v0`` (nothing is imported until it
    is made).

    :param env_id: A Gymnasium id
    :return: Whether it is of that form (registered now or before)
    """
    match = _ID.match(env_id)
    if match is None:
        return False
    if env_id not in gym.registry:
        # The env checker would warn at the padding's bounds [0, 0] (low == high); the joint view is tested on its own
        module = match["module"].replace("-", ".")
        gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"module": module}, disable_env_checker=True)
    return True


def mpe2_team_table(module: str) -> dict[str, list[str]] | None:
    """The shipped team table of an MPE2 scenario module (``"mpe2.simple_tag_v4"``), None for any other module."""
    if not module.startswith("mpe2."):
        return None
    tables = yaml.safe_load(TEAMS_FILE.read_text())
    return tables.get(module.removeprefix("mpe2."))


def _opponent(team: str, spec: Any) -> Opponent:
    """An opponent as a YAML config gives it: ``"random"``, or ``{"algo": ..., "path": ...}`` of a saved model."""
    if isinstance(spec, Mapping):
        from sb3_demaddpg.common.off_policy import MultiAgentOffPolicyAlgorithm
        from sb3_demaddpg.demaddpg import DEMADDPG
        from sb3_demaddpg.maddpg import MADDPG
        from sb3_demaddpg.matd3 import MATD3

        algorithms: dict[str, type[MultiAgentOffPolicyAlgorithm]] = {"demaddpg": DEMADDPG, "maddpg": MADDPG, "matd3": MATD3}
        if set(spec) != {"algo", "path"} or spec["algo"] not in algorithms:
            raise ValueError(
                f"opponents[{team!r}] as a mapping must be {{'algo': one of {sorted(algorithms)}, 'path': the model file}}, "
                f"got {dict(spec)!r}"
            )
        return cast(Opponent, algorithms[spec["algo"]].load(spec["path"], buffer_size=1))  # predict() and agent_names
    return spec


def _parallel_env(module: str, env_kwargs: Mapping[str, Any]) -> Any:
    try:
        env_module = importlib.import_module(module)
    except ImportError as error:
        raise ValueError(f"cannot import the PettingZoo env module {module!r}: {error}") from error
    if not callable(getattr(env_module, "parallel_env", None)):
        raise ValueError(f"module {module!r} has no parallel_env function, so it is not a PettingZoo env module")
    return env_module.parallel_env(**env_kwargs)


def make_parallel_env(env_id: str, **env_kwargs: Any) -> Any:
    """
    The PettingZoo ``ParallelEnv`` of an id, without the joint view: ``<module>.parallel_env(**env_kwargs)``.

    :param env_id: An id of the form ``PettingZoo/<module, "-" for ".">-v0``
    :param env_kwargs: The ``parallel_env`` keywords
    """
    match = _ID.match(env_id)
    if match is None:
        raise ValueError(f"env_id must be of the form '{NAMESPACE}/<module, - for .>-v0', got {env_id!r}")
    return _parallel_env(match["module"].replace("-", "."), env_kwargs)


def make_joint_env(
    module: str,
    teams: Mapping[str, Sequence[str]] | None = None,
    opponents: Mapping[str, Any] | None = None,
    agents_can_leave: bool | None = None,
    **env_kwargs: Any,
) -> PettingZooJointEnv:
    """
    The joint view of ``<module>.parallel_env(**env_kwargs)``: the entry point of the ``PettingZoo/...-v0`` ids.

    :param module: The PettingZoo env module, e.g. ``"mpe2.simple_tag_v4"``
    :param teams: Each team's members; None: the shipped table of an MPE2 scenario, else one team
    :param opponents: Fixed teams: ``"random"``, a function, a model, or ``{"algo": ..., "path": ...}``
    :param agents_can_leave: As ``PettingZooJointEnv``'s
    :param env_kwargs: The ``parallel_env`` keywords
    """
    parallel_env = _parallel_env(module, env_kwargs)
    table = teams if teams is not None else mpe2_team_table(module)
    if table is not None:
        table = resolve_teams(list(parallel_env.possible_agents), table)
    fixed = {team: _opponent(team, spec) for team, spec in (opponents or {}).items()}
    return PettingZooJointEnv(parallel_env, teams=table, opponents=fixed or None, agents_can_leave=agents_can_leave)


def register_mpe2_ids() -> list[str]:
    """Register ``PettingZoo/mpe2-<scenario>-v0`` for every MPE2 scenario of the team table; the ids."""
    ids = [pettingzoo_id(f"mpe2.{scenario}") for scenario in yaml.safe_load(TEAMS_FILE.read_text())]
    for env_id in ids:
        register_pettingzoo_id(env_id)
    return ids
