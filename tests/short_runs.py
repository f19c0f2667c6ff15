"""Short grid runs on an MPE2 scenario, for the tests of the checks that play a grid's final models."""

from sb3_demaddpg.experiments import RunSpec

SHORT = {"max_cycles": 10}


def three_short_runs(env_id: str) -> list[RunSpec]:
    """
    MADDPG and DE-MADDPG for 160 steps and random moves, seed 3, 3 test episodes of 10 steps each.

    :param env_id: The scenario's id (``PettingZoo/mpe2-<scenario>-v0``)
    :return: The specs in the order MADDPG, random moves, DE-MADDPG
    """
    return [
        RunSpec(
            algo,
            seed=3,
            budget=budget,
            eval_interval=80,
            hyperparams={"learning_starts": 0, "batch_size": 32, "buffer_size": 2000} if budget else {},
            env_kwargs=SHORT,
            n_envs=4 if budget else None,
            eval_episodes=3,
            env_id=env_id,
        )
        for algo, budget in (("maddpg", 160), ("random", 0), ("demaddpg", 160))
    ]
