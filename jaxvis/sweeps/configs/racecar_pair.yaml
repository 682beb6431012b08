# The second evidence round on Racecar40 (paper Fig. 5): PPO and IPG, 5 seeds x 25 seasons of
# 1024 steps (half the paper's 50), 10 validation episodes, 4 sub-envs a seed, one seed per
# block, as the Kuka headline. The chance lines are chance.yaml's racecar points (random
# -106.9, zero -106.6 mean episode return). The question is whether the Kuka ordering holds
# on Racecar (claims/racecar_pair.yaml); the original's own Racecar plots put every method
# at about -106, the chance level.
name: racecar-pair
description: PPO and IPG on Racecar40, 5 seeds x 25 seasons (paper Fig. 5, reduced)
base: {env: racecar, seeds: 5, seed_block: 1, envs_per_seed: 4, seasons: 25, season_steps: 1024,
       eval_episodes: 10}
points:
  - {name: ppo, algo: ppo}
  - {name: ipg, algo: ipg}
