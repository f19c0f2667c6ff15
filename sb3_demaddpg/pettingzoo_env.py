"""The old path of :mod:`sb3_demaddpg.pettingzoo.joint_env`, kept for existing imports."""

from sb3_demaddpg.pettingzoo.joint_env import (
    GlobalRewardFn,
    LocalRewardsFn,
    ModelOpponent,
    Opponent,
    PettingZooJointEnv,
    ScriptedPolicy,
)

__all__ = ["GlobalRewardFn", "LocalRewardsFn", "ModelOpponent", "Opponent", "PettingZooJointEnv", "ScriptedPolicy"]
