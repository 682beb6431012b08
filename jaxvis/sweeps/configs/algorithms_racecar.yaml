# Paper Fig. 5: the same comparison on RacecarZED, images resized to 40x40, 20-step episodes.
# Paper protocol: 50 seasons of 1024 steps.
name: algorithms-racecar
description: algorithm comparison on Racecar40 (paper Fig. 5)
base: {env: racecar, seeds: 5, seasons: 50, season_steps: 1024, eval_episodes: 50}
points:
  - {name: sac, algo: sac}
  - {name: ppo, algo: ppo}
  - {name: ipg, algo: ipg}
  - {name: ipg-her-future, algo: ipg, her: future}
  - {name: ipg-her-future-luong2, algo: ipg, her: future, attention: luong, arch: 2}
