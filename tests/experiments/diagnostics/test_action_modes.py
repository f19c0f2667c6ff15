"""sb3_demaddpg.experiments.diagnostics.action_modes: every action mode's runs side by side, FlyToNavigator beside them."""

import math

import pandas as pd

from sb3_demaddpg.experiments.diagnostics import action_modes
from sb3_demaddpg.experiments.suites.learn import suite as learn


def test_steps_to_is_the_first_evaluation_at_the_level() -> None:
    steps_to = action_modes.steps_to
    curve = pd.DataFrame({"steps": [30, 10, 20, 40], "success_rate": [0.96, 0.5, 0.95, 0.9]})
    assert steps_to(curve) == 20
    assert math.isnan(steps_to(curve, level=0.99))  # never reached


def test_table_reports_each_mode_with_the_script_beside_it(tmp_path) -> None:
    argv = ["--algos", "demaddpg", "--seeds", "0", "1", "--n", "3", "--budget", "64", "--eval-interval", "32"]
    argv += ["--eval-episodes", "5", "--workers", "1", "--out", str(tmp_path), "--set", "n_envs=4"]
    argv += ["--set", "learning_starts=16", "--set", "max_steps=10"]
    for mode in ("polar", "discrete"):
        learn.main([*argv, "--label", mode, "--set", f"action_mode={mode}"])
    text = action_modes.table(tmp_path, episodes=5)
    rows = [line for line in text.splitlines() if line.startswith("| polar (polar) | demaddpg | 2 |")]
    assert len(rows) == 1 and "| discrete (discrete) | demaddpg | 2 |" in text
    assert "| polar | demaddpg |" in text  # the marks table
