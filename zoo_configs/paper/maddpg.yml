# MADDPG with the paper's Table 2: gamma 0.99, tau 0.1, batch 1024, replay buffer 200,000, learning rates 1e-3
# (actor and critics), 20,000 episodes of at most 200 steps; networks of section 5.2. Everything else is the
# algorithm's default. demaddpg.yml and maddpg.yml here differ only where the methods differ.
#
# The episode budget. rl-zoo3 counts env steps only (n_timesteps, summed over the n_envs clusters), and an episode
# ends early when the network reconnects, so 20,000 episodes are *at most* 20,000 * 200 = 4,000,000 env steps, fewer
# as the policy learns. n_timesteps is that upper bound, and StopTrainingOnMaxEpisodes ends training at exactly
# 20,000 episodes. It counts per env: it stops after max_episodes * n_envs episodes in all (the clusters' episodes
# together), so max_episodes = 20,000 / n_envs = 1,250 with 16 clusters; change n_envs and max_episodes together.
#
# The update ratio. Algorithm 1 makes one update per env step. One vectorised step here is n_envs = 16 env steps, so
# gradient_steps: 16 (with train_freq: 1) keeps one update per transition, as the paper; it is slow on a CPU.
UAVCluster-v0:
  n_timesteps: 4000000  # 20,000 episodes * 200 steps, an upper bound: the callback below stops at 20,000 episodes
  n_envs: 16
  callback:
    - stable_baselines3.common.callbacks.StopTrainingOnMaxEpisodes:
        max_episodes: 1250  # per env: 1,250 * 16 clusters = 20,000 episodes
  vec_env_class: sb3_demaddpg.ClusterVecEnv
  env_kwargs:
    n_uavs: 8
    max_steps: 200
  policy: MlpPolicy
  learning_rate: 0.001
  critic_learning_rate: 0.001
  buffer_size: 200000
  batch_size: 1024
  tau: 0.1
  gamma: 0.99
  train_freq: 1
  gradient_steps: 16
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64]))"
