# MATD3 on the MPE2 scenarios in the joint view: `sb3-demaddpg train --algo matd3 --env PettingZoo/mpe2-simple_tag_v4-v0`.
# One entry per scenario, with its team table (the same as sb3_demaddpg/pettingzoo/teams.yml, which a test checks). Discrete
# moves; `--env-kwargs continuous_actions:True` gives Box actions. The hyperparameters are the algorithms' shared
# defaults, not tuned for MPE2. `diff zoo_configs/mpe2/maddpg.yml zoo_configs/mpe2/matd3.yml` shows MATD3's own keys.
PettingZoo/mpe2-simple_v3-v0: &mpe2
  n_timesteps: 250000  # env steps: 10,000 episodes of 25 steps
  n_envs: 8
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
  discrete_gradient: expected
  logit_reg: 0.001
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[64, 64]))"
  reward: individual  # each agent's own reward, as openai/maddpg
  policy_delay: 2  # MATD3's own: the actors and every target update every 2nd gradient step, as SB3's TD3
  target_policy_noise: 0.2  # MATD3's own: target smoothing noise (Box actions; discrete targets sample the target actor)
  target_noise_clip: 0.5  # MATD3's own
  env_kwargs:
    max_cycles: 25
    teams:
      agents: [agent_0]

PettingZoo/mpe2-simple_spread_v4-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      agents: ['agent_*']

PettingZoo/mpe2-simple_reference_v3-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      agents: ['agent_*']

PettingZoo/mpe2-simple_formation_v2-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      agents: ['agent_*']

PettingZoo/mpe2-simple_line_v2-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      agents: ['agent_*']

PettingZoo/mpe2-simple_speaker_listener_v4-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      team: [speaker_0, listener_0]

PettingZoo/mpe2-simple_adversary_v3-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      adversaries: ['adversary_*']
      agents: ['agent_*']

PettingZoo/mpe2-simple_tag_v4-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      adversaries: ['adversary_*']
      agents: ['agent_*']

PettingZoo/mpe2-simple_push_v3-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      adversaries: ['adversary_*']
      agents: ['agent_*']

PettingZoo/mpe2-simple_crypto_v3-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      speakers: [alice_0, bob_0]
      eavesdropper: [eve_0]

PettingZoo/mpe2-simple_world_comm_v3-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      adversaries: [leadadversary_0, 'adversary_*']
      agents: ['agent_*']

PettingZoo/mpe2-collect_treasure_v1-v0:
  <<: *mpe2
  env_kwargs:
    max_cycles: 25
    teams:
      agents: ['collector_*', 'deposit_*']
