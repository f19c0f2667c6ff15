# MATD3 for rl-zoo3: `python -m sb3_demaddpg.zoo train --algo matd3 --env UAVCluster-v0` (or `sb3-demaddpg train ...`).
# maddpg.yml has the same keys in the same order, and their values:
# `diff zoo_configs/maddpg.yml zoo_configs/matd3.yml` shows only MATD3's own keys.
UAVCluster-v0: &paper_task
  n_timesteps: 200000  # env steps over all clusters (one env step moves every UAV of one cluster once)
  n_envs: 16
  vec_env_class: sb3_demaddpg.ClusterVecEnv  # the 16 clusters stepped as one batch (rl-zoo3's --vec-env is ignored)
  env_kwargs:  # ClusterConfig fields; --env-kwargs n_uavs:10 merges into them
    n_uavs: 8
  policy: MlpPolicy
  learning_rate: 0.0003
  critic_learning_rate: 0.001
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.95
  train_freq: 2
  gradient_steps: 1
  exploration_noise: 0.1  # epsilon-greedy (discrete moves); never rl-zoo3's noise_type for these algorithms
  gumbel_temperature: 1.0
  straight_through: true  # only with discrete_gradient: gumbel
  discrete_gradient: expected  # the actors ascend the critics' expectation over their softmax
  logit_reg: 0.001
  max_grad_norm: 0.5
  share_parameters: false
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64]))"
  reward: team
  policy_delay: 2  # MATD3's own: the actors and every target update every 2nd gradient step, as SB3's TD3
  target_policy_noise: 0.2  # MATD3's own: target smoothing noise (Box actions; discrete targets sample the target actor)
  target_noise_clip: 0.5  # MATD3's own

# The test id trains as the training id does (walls and collisions end its episodes).
UAVClusterTest-v0: *paper_task

# The new tasks (uav_cluster.tasks): the candidate the tasks' learning grid chose on UAVClusterJam-v0 (tuning seed 105,
# docs/TASKS_RESULTS.md), over UAVCluster-v0's settings: one network for every UAV, the neighbour slots read as a set,
# order-free critics, and one update per 16 env steps. The task's own fields come from its registration, env_kwargs
# override them.
UAVClusterJam-v0: &jam_task
  <<: *paper_task
  train_freq: 1
  share_parameters: true
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64]), set_encoder='deepsets', critic_encoder='set')"
UAVClusterJamTest-v0: *jam_task

UAVClusterHold-v0: &hold_task
  <<: *jam_task
UAVClusterHoldTest-v0: *hold_task

# Every UAV sees every other UAV (observation="all", UAVCluster-v0's geometry): the jamming task's settings, whose set
# encoders read the n - 1 slots in any order.
UAVClusterAll-v0: &all_task
  <<: *jam_task
UAVClusterAllTest-v0: *all_task
