# Paper Fig. 4: SAC, PPO, IPG, IPG+HER and IPG+HER+attention on KukaDiverseObject grasping.
# Paper protocol: 35 seasons of 1024 steps, 50 validation episodes, at least 5 seeds
# (docs/protocol.md §17).
name: algorithms-kuka
description: algorithm comparison on Kuka grasping (paper Fig. 4)
base: {env: kuka, seeds: 5, seasons: 35, season_steps: 1024, eval_episodes: 50}
points:
  - {name: sac, algo: sac}
  - {name: ppo, algo: ppo}
  - {name: ipg, algo: ipg}
  - {name: ipg-her-future, algo: ipg, her: future}
  # The paper's best attention on Kuka (Fig. 6: Luong-2, Bahdanau-0, Bahdanau-2).
  - {name: ipg-her-future-luong2, algo: ipg, her: future, attention: luong, arch: 2}
