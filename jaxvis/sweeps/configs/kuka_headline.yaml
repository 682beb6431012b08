# The headline comparison on Kuka grasping: the paper's Fig. 4 protocol for PPO, IPG and
# IPG+HER future, except 20 seasons instead of 35 and 10 validation episodes a season instead
# of 50 (what 2 cores can run: docs/protocol.md §17), 5 seeds each, one seed per block so that
# each finished seed can be kept as soon as it ends. The chance line is the zero baseline of
# chance.yaml. A sweep does not pick run.py's automatic env count (it would change with the
# machine and with it the results and the store's keys), so the layout is fixed here: 4
# sub-envs per seed, run.py's choice for 1 seed on 2 cores and the calibrated layout
# (benchmarks/README.md); with the default of 1 a Kuka season takes nearly twice as long.
name: kuka-headline
description: PPO, IPG and IPG+HER future on Kuka, 5 seeds x 20 seasons (paper Fig. 4, reduced)
base: {env: kuka, seeds: 5, seed_block: 1, envs_per_seed: 4, seasons: 20, season_steps: 1024,
       eval_episodes: 10}
points:
  - {name: ppo, algo: ppo}
  - {name: ipg, algo: ipg}
  - {name: ipg-her-future, algo: ipg, her: future}
