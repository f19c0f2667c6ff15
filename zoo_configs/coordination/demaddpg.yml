# DE-MADDPG on the UAV tasks with the decomposition that does not depend on the critics' scales, the same on every task
# (the coordination suite's choice on the tuning seed 105, docs/TASKS_RESULTS.md notes 12 and on):
#   python -m sb3_demaddpg.zoo train --algo demaddpg --env UAVClusterHold-v0 --conf-file zoo_configs/coordination/demaddpg.yml
# decomposition: scaled puts each critic's values in units of its running own-move spread, so that local_weight is the
# ratio of the two critics' votes. zoo_configs/demaddpg.yml keeps the settings of the published grids (eq. 15's sum).
UAVCluster-v0: &flat_task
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
  exploration_noise: 0.1  # epsilon-greedy (discrete moves)
  gumbel_temperature: 1.0
  straight_through: true  # only with discrete_gradient: gumbel
  discrete_gradient: expected  # the actors ascend the critics' expectation over their softmax
  logit_reg: 0.001
  max_grad_norm: 0.5
  share_parameters: false
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64], local_qf=[64]))"
  local_weight: 3.0
  local_critics: twin
  joint_actions: replay
  decomposition: scaled
UAVClusterTest-v0: *flat_task

# The tasks whose UAVs see slots (neighbours, or every UAV): one network for every UAV, the slots read as a set,
# order-free critics, one update per 16 env steps (the tasks suite's choice on the jamming task).
UAVClusterJam-v0: &slot_task
  <<: *flat_task
  train_freq: 1
  share_parameters: true
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64], local_qf=[64]), set_encoder='deepsets', critic_encoder='set')"
UAVClusterJamTest-v0: *slot_task
UAVClusterHold-v0: *slot_task
UAVClusterHoldTest-v0: *slot_task
UAVClusterAll-v0: *slot_task
UAVClusterAllTest-v0: *slot_task
