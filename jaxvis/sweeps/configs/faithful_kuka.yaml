# The second evidence round's faithful pair on Kuka: PPO and IPG with `--preset original`,
# every code path the authors' code had (docs/protocol.md §16, its preset column: the
# clipped-action likelihood, per-dimension ratios, time limits as terminal, the missing /255
# on each episode's first observation; for IPG also the off-policy weight nu / 128, no target
# network, the DPG gradient through Q's state input, the [128] x [128, 1] baseline and critic
# broadcasts and the sampled validation policy). The layout is the headline's
# (kuka_headline.yaml: 20 seasons x 1024 steps, 10 validation episodes, 4 sub-envs a seed,
# one seed per block), so each point pairs with its corrected counterpart there.
name: faithful-kuka
description: PPO and IPG with --preset original on Kuka, 5 seeds x 20 seasons (paper Fig. 4)
base: {env: kuka, seeds: 5, seed_block: 1, envs_per_seed: 4, seasons: 20, season_steps: 1024,
       eval_episodes: 10, preset: original}
points:
  - {name: ppo-original, algo: ppo}
  - {name: ipg-original, algo: ipg}
