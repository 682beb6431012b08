# The headline comparison on Kuka grasping: the paper's Fig. 4 protocol for PPO, IPG and
# IPG+HER future, except 20 seasons instead of 35 and 10 validation episodes a season instead
# of 50 (what 2 cores can run: docs/protocol.md §17), 5 seeds each, one seed per block so that
# each finished seed can be kept as soon as it ends. The chance line is the zero baseline of
# chance.yaml.
name: kuka-headline
description: PPO, IPG and IPG+HER future on Kuka, 5 seeds x 20 seasons (paper Fig. 4, reduced)
base: {env: kuka, seeds: 5, seed_block: 1, seasons: 20, season_steps: 1024, eval_episodes: 10}
points:
  - {name: ppo, algo: ppo}
  - {name: ipg, algo: ipg}
  - {name: ipg-her-future, algo: ipg, her: future}
