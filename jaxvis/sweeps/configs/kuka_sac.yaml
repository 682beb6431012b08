# The second evidence round's SAC on Kuka: the paper's Fig. 4 SAC with the original schedule
# (20 gradient steps after every 20 finished episodes; docs/protocol.md §9) in the headline's
# layout (kuka_headline.yaml: 20 seasons x 1024 steps, 10 validation episodes, 4 sub-envs a
# seed, one seed per block), so that it pairs with the headline's IPG: the paper's "IPG beats
# SAC on Kuka" (claims/kuka.yaml) has had no data.
name: kuka-sac
description: SAC on Kuka, 5 seeds x 20 seasons, the headline's layout (paper Fig. 4, reduced)
base: {env: kuka, seeds: 5, seed_block: 1, envs_per_seed: 4, seasons: 20, season_steps: 1024,
       eval_episodes: 10}
points:
  - {name: sac, algo: sac}
