# The mechanism study on the probe task (docs/protocol.md §17): does HER help where its goal
# means something? On ImageReachGoalEasy the reset frame shows the dot on the target, so the
# desired goal (the episode's first frame) is the goal image, and the step is 0.3 (at the
# default 0.15 IPG went from 0.10 to 0.19 training success in this budget:
# docs/runs/probe_step015/). 10 seeds a point in blocks of 5, 100 seasons of 512 env steps
# (51 200 a seed), 20 validation episodes a season; the small networks and gamma of the probe
# learning tests (tests/agents/probe.py), the same for every point. Pixel HER uses h = 0.6:
# between 16x16 frames 0 is the same image, 0.4-0.5 a dot moved by 0.02 of the arena, >= 0.88
# dots that no longer overlap (the paper's 0.3 was set for 48x48 Kuka frames). The two
# future-F points use the paper's absolute h = 0.3 on the torso's features and the scale-free
# threshold (her_threshold_scale=median).
name: probe-mechanism
description: IPG, PPO, SAC and IPG+HER goal strategies on ImageReachGoalEasy (probe mechanism study)
base:
  env: reach-goal-easy
  seeds: 10
  seed_block: 5
  envs_per_seed: 16
  workers: 1
  seasons: 100
  season_steps: 512
  eval_episodes: 20
  checkpoint_every: 10
points:
  - name: ipg
    algo: ipg
    set: &ipg_set  # shared by the IPG+HER points
      agent.num_epochs: 4
      agent.num_minibatches: 4
      agent.replay_batch_size: 64
      agent.learning_rate: 1.0e-3
      agent.gamma: 0.9
      agent.gae_lambda: 0.9
      agent.target_keep: 0.78  # the one-season target lag at 4 critic steps: exp(-1/4)
      agent.network.num_q: 1
      agent.network.conv_filters: [8, 8, 8]
      agent.network.torso_hidden: [32, 32]
      agent.network.actor_hidden: [32]
      agent.network.value_hidden: [32]
      agent.network.q_state_hidden: [16]
      agent.network.q_action_hidden: [16]
      agent.network.q_hidden: [32]
      agent.network.log_std_init: -0.5
  - {name: ipg-her-future, algo: ipg, her: future, set: {<<: *ipg_set, her_threshold: 0.6}}
  - {name: ipg-her-final, algo: ipg, her: final, set: {<<: *ipg_set, her_threshold: 0.6}}
  - {name: ipg-her-success, algo: ipg, her: success, set: {<<: *ipg_set, her_threshold: 0.6}}
  - {name: ipg-her-future-F, algo: ipg, her: future-F, set: *ipg_set}
  - name: ipg-her-future-F-median
    algo: ipg
    her: future-F
    set: {<<: *ipg_set, her_threshold_scale: median}
  - name: ppo
    algo: ppo
    set:
      agent.num_epochs: 4
      agent.num_minibatches: 4
      agent.learning_rate: 1.0e-3
      agent.gamma: 0.9
      agent.gae_lambda: 0.9
      agent.network.conv_filters: [8, 8, 8]
      agent.network.torso_hidden: [32, 32]
      agent.network.actor_hidden: [32]
      agent.network.value_hidden: [32]
      agent.network.log_std_init: -0.5
  # The original schedule (20 gradient steps every 20 finished episodes): 2560 gradient steps
  # in a seed's 51 200 env steps.
  - name: sac
    algo: sac
    set:
      agent.learning_rate: 1.0e-3
      agent.gamma: 0.9
      agent.batch_size: 64
      agent.network.conv_filters: [8, 8, 8]
      agent.network.torso_hidden: [64, 32]
      agent.network.actor_hidden: [32]
      agent.network.q_state_hidden: [32]
      agent.network.q_action_hidden: [16]
      agent.network.q_hidden: [32]
      agent.network.log_std_init: -1.0
