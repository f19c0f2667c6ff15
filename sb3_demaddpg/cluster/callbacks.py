"""Callbacks: the task's evaluation (``uav_cluster.evaluate_cluster``) during training, with SB3's EvalCallback interface."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EventCallback
from stable_baselines3.common.vec_env import VecNormalize

from uav_cluster import ClusterConfig, ClusterEvaluation, evaluate_cluster
from uav_cluster.config import make_config

EVAL_SEED = 1_000_000  # seed of the first test episode: far from the training seeds, the same at every evaluation


def success_score(evaluation: ClusterEvaluation, max_steps: int) -> float:
    """
    One number that orders evaluations by success rate, ties broken by fewer steps to connect.

    ``success_rate - (mean_steps_to_connect / max_steps) / (n_episodes + 1)``, with ``mean_steps_to_connect =
    max_steps`` when no episode succeeded. The penalty is below ``1 / (n_episodes + 1)``, smaller than one more
    successful episode (``1 / n_episodes``), so a higher success rate always wins; among equal success rates the
    faster policy wins. It is the Optuna objective of ``python -m sb3_demaddpg.zoo train -optimize`` and the "best
    model" criterion of :class:`ClusterEvalCallback`.

    :param evaluation: the result of ``evaluate_cluster``
    :param max_steps: the episode step limit (``ClusterConfig.max_steps``)
    """
    return score_of(evaluation.success_rate, evaluation.mean_steps_to_connect, evaluation.n_episodes, max_steps)


def score_of(success_rate: float, mean_steps_to_connect: float, n_episodes: int, max_steps: int) -> float:
    """
    :func:`success_score` from an evaluation's numbers (as the experiment runner stores them).

    :param success_rate: fraction of successful test episodes
    :param mean_steps_to_connect: over the successful ones; NaN where none succeeded
    :param n_episodes: test episodes
    :param max_steps: the episode step limit
    """
    if not (isinstance(max_steps, int | np.integer) and max_steps >= 1):
        raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
    steps_fraction = 1.0 if math.isnan(mean_steps_to_connect) else min(mean_steps_to_connect / max_steps, 1.0)
    return float(success_rate - steps_fraction / (n_episodes + 1))


class _NormalizedPredictor:
    """A model whose observations go through the training ``VecNormalize``'s observation statistics first."""

    def __init__(self, model: Any, vec_normalize: VecNormalize) -> None:
        self.model = model
        self.vec_normalize = vec_normalize

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        obs = self.vec_normalize.normalize_obs(observation)
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


class ClusterEvalCallback(EventCallback):
    """
    Evaluate the policy on the UAV cluster's test episodes every ``eval_freq`` calls, with the task's own metrics.

    A drop-in for SB3's ``EvalCallback`` on the UAV cluster (rl-zoo3's ``--eval-freq`` / ``--eval-episodes`` drive it
    in ``python -m sb3_demaddpg.zoo train``), but it needs no eval env: each evaluation is one call of
    :func:`uav_cluster.evaluate_cluster` (all episodes batched; episode k starts from seed ``seed + k``, so every
    evaluation faces the same placements). It logs

    - ``eval/success_rate``: fraction of episodes that reconnected without a boundary failure,
    - ``eval/mean_steps_to_connect``: mean length of the successful episodes (not logged when none succeeded),
    - ``eval/exceed_rate``: fraction of episodes in which some UAV tried to leave the state space,
    - ``eval/mean_reward``: mean team return (SB3's tag), ``eval/mean_ep_length``: mean episode length,

    keeps ``best_model.zip`` (highest :func:`success_score`: success rate, ties broken by fewer steps) and writes
    ``evaluations.npz`` with SB3's keys (``timesteps``, ``results``: team returns, ``ep_lengths``, ``successes``) plus
    ``exceeded``, so rl-zoo3's plot scripts read it.

    Test episodes: by default those of the training env's config with ``boundary="fail"`` (the paper's test env);
    ``config`` replaces that base, ``env_kwargs`` override its fields. Observations are normalised with the training
    ``VecNormalize`` statistics when there is one.

    :param eval_freq: Evaluate every ``eval_freq`` calls of the callback, i.e. vectorised steps (as ``EvalCallback``:
        with ``n_envs`` envs that is every ``eval_freq * n_envs`` env steps); <= 0: never
    :param n_eval_episodes: Test episodes per evaluation
    :param seed: Seed of the first test episode
    :param config: Base config of the test episodes (used as given); default: the training env's, with
        ``boundary="fail"``
    :param env_kwargs: ``ClusterConfig`` fields overriding the base (e.g. ``{"boundary": "rebound"}``)
    :param deterministic: Deterministic actions
    :param batch_size: Episodes stepped together (default: all)
    :param best_model_save_path: Folder of ``best_model.zip`` (None: not saved)
    :param log_path: Folder of ``evaluations.npz`` (None: not written)
    :param callback_on_new_best: Callback triggered on a new best model
    :param callback_after_eval: Callback triggered after every evaluation (it can read ``parent.last_evaluation``)
    :param eval_at_end_if_none: Also evaluate when training ends if no evaluation has run (a run shorter than
        ``eval_freq`` calls), so that ``best_model.zip`` and ``evaluations.npz`` exist after every run with
        ``eval_freq > 0``; the evaluations that do run are unchanged
    :param verbose: 0 silent, 1 one line per evaluation
    """

    def __init__(
        self,
        eval_freq: int = 10_000,
        n_eval_episodes: int = 100,
        seed: int = EVAL_SEED,
        config: ClusterConfig | None = None,
        env_kwargs: dict[str, Any] | None = None,
        deterministic: bool = True,
        batch_size: int | None = None,
        best_model_save_path: str | None = None,
        log_path: str | None = None,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        eval_at_end_if_none: bool = False,
        verbose: int = 1,
    ) -> None:
        super().__init__(callback_after_eval, verbose=verbose)
        if not isinstance(eval_freq, int | np.integer):
            raise ValueError(f"eval_freq must be an int, got {eval_freq!r}")
        if not (isinstance(n_eval_episodes, int | np.integer) and n_eval_episodes >= 1):
            raise ValueError(f"n_eval_episodes must be an int >= 1, got {n_eval_episodes!r}")
        if not isinstance(seed, int | np.integer):
            raise ValueError(f"seed must be an int, got {seed!r}")
        if config is not None and not isinstance(config, ClusterConfig):
            raise ValueError(f"config must be a ClusterConfig or None, got {type(config).__name__}")
        self.eval_freq = int(eval_freq)
        self.n_eval_episodes = int(n_eval_episodes)
        self.seed = int(seed)
        self.env_kwargs = dict(env_kwargs or {})
        # Fail at construction on a bad field, not at the first evaluation
        self.eval_config: ClusterConfig | None = None if config is None else make_config(config, **self.env_kwargs)
        if config is None:
            make_config(None, **self.env_kwargs)
        self.deterministic = deterministic
        self.batch_size = batch_size
        self.eval_at_end_if_none = eval_at_end_if_none
        self.best_model_save_path = best_model_save_path
        self.log_path = None if log_path is None else os.path.join(log_path, "evaluations")
        self.callback_on_new_best = callback_on_new_best
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.parent = self

        self.last_evaluation: ClusterEvaluation | None = None
        self.evaluations: list[ClusterEvaluation] = []
        self.evaluations_timesteps: list[int] = []
        self.last_score = -math.inf
        self.best_score = -math.inf
        # EvalCallback's attributes, for code written against it
        self.last_mean_reward = -math.inf
        self.best_mean_reward = -math.inf

    def _init_callback(self) -> None:
        if self.eval_config is None:
            try:
                train_config = self.training_env.get_attr("config", indices=[0])[0]
            except AttributeError as error:
                raise ValueError(
                    "ClusterEvalCallback reads the test episodes' config from the training env's `config` attribute, "
                    f"which {type(self.training_env).__name__} does not have; pass config= (a ClusterConfig)"
                ) from error
            if not isinstance(train_config, ClusterConfig):
                raise ValueError(f"the training env's `config` is not a ClusterConfig but {type(train_config).__name__}")
            self.eval_config = make_config(train_config, **{"boundary": "fail", **self.env_kwargs})
        if self.best_model_save_path is not None:
            os.makedirs(self.best_model_save_path, exist_ok=True)
        if self.log_path is not None:
            os.makedirs(os.path.dirname(self.log_path), exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)

    def evaluate(self) -> ClusterEvaluation:
        """Run the test episodes now and return their metrics (nothing is logged or saved)."""
        assert self.eval_config is not None, "the callback is not initialised (call init_callback(model) first)"
        vec_normalize = self.model.get_vec_normalize_env()
        policy: Any = self.model if vec_normalize is None else _NormalizedPredictor(self.model, vec_normalize)
        return evaluate_cluster(
            policy,
            self.n_eval_episodes,
            seed=self.seed,
            deterministic=self.deterministic,
            config=self.eval_config,
            batch_size=self.batch_size,
        )

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        return self._evaluate_and_log()

    def _on_training_end(self) -> None:
        # A run shorter than eval_freq would leave no best_model.zip: evaluate the final policy once
        if self.eval_at_end_if_none and self.eval_freq > 0 and self.n_calls > 0 and not self.evaluations:
            self._evaluate_and_log()

    def _evaluate_and_log(self) -> bool:
        """Evaluate now, log, keep the best model and run the child callbacks; return whether training goes on."""
        assert self.eval_config is not None
        result = self.evaluate()
        self.last_evaluation = result
        self.evaluations.append(result)
        self.evaluations_timesteps.append(self.num_timesteps)
        self.last_score = success_score(result, self.eval_config.max_steps)
        self.last_mean_reward = result.mean_team_return
        self._save_log()

        if self.verbose >= 1:
            print(
                f"Eval num_timesteps={self.num_timesteps}, success rate={100 * result.success_rate:.1f}%, "
                f"steps to connect={result.mean_steps_to_connect:.1f}, exceed rate={100 * result.exceed_rate:.1f}%, "
                f"team return={result.mean_team_return:.2f} +/- {result.std_team_return:.2f}"
            )
        self.logger.record("eval/success_rate", result.success_rate)
        if not math.isnan(result.mean_steps_to_connect):
            self.logger.record("eval/mean_steps_to_connect", result.mean_steps_to_connect)
        self.logger.record("eval/exceed_rate", result.exceed_rate)
        self.logger.record("eval/mean_reward", result.mean_team_return)
        self.logger.record("eval/mean_ep_length", float(np.mean(result.steps)))
        # Dump so that the evaluation is logged at the right timestep
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)

        continue_training = True
        if self.last_score > self.best_score:
            if self.verbose >= 1:
                print("New best success rate!")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_score = self.last_score
            self.best_mean_reward = self.last_mean_reward
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training

    def _save_log(self) -> None:
        if self.log_path is None:
            return
        np.savez(
            self.log_path,
            timesteps=np.array(self.evaluations_timesteps),
            results=np.stack([e.team_return for e in self.evaluations]),
            ep_lengths=np.stack([e.steps for e in self.evaluations]),
            successes=np.stack([e.success for e in self.evaluations]),
            exceeded=np.stack([e.exceeded for e in self.evaluations]),
        )

    def update_child_locals(self, locals_: dict[str, Any]) -> None:
        if self.callback is not None:
            self.callback.update_locals(locals_)
