"""The old home of the PettingZoo env target's helpers, now :mod:`sb3_demaddpg.experiments.targets`."""

from sb3_demaddpg.experiments.targets import (
    TEAM_EVAL_COLUMNS,
    check_env_id,
    env_folder,
    make_team_test_env,
    team_env_facts,
    team_eval_rows,
)

__all__ = ["TEAM_EVAL_COLUMNS", "check_env_id", "env_folder", "make_team_test_env", "team_env_facts", "team_eval_rows"]
