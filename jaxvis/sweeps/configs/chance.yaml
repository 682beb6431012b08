# Chance levels of every task: uniform random and zero actions through the same harness
# (jaxvis/agents/chance.py). 2 seeds x 4 seasons x 125 validation episodes = 1000 validation
# episodes per point, plus each season's 64 training steps per seed (the training-panel
# chance line). Seasons are short so a --max-hours deadline can stop between them.
name: chance
description: random and zero baselines on Kuka (train and test objects), Racecar40, ImageReach variants
base: {seeds: 2, envs_per_seed: 2, seasons: 4, season_steps: 64, eval_episodes: 125}
grid:
  env: [reach, reach-goal, reach-goal-easy, racecar, kuka, kuka-test]
  algo: [random, zero]
