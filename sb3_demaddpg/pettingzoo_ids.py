"""The old path of :mod:`sb3_demaddpg.pettingzoo.ids`, kept for existing imports."""

from sb3_demaddpg.pettingzoo.ids import (
    ENTRY_POINT,
    NAMESPACE,
    make_joint_env,
    make_parallel_env,
    mpe2_team_table,
    pettingzoo_id,
    register_mpe2_ids,
    register_pettingzoo_id,
)

__all__ = [
    "ENTRY_POINT",
    "NAMESPACE",
    "make_joint_env",
    "make_parallel_env",
    "mpe2_team_table",
    "pettingzoo_id",
    "register_mpe2_ids",
    "register_pettingzoo_id",
]
