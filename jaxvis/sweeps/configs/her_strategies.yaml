# Paper Fig. 8: HER goal choices on IPG, Kuka; '-F' measures the goal distance on the feature
# network's outputs instead of normalised pixels. 'none' is plain IPG, the baseline.
name: her-strategies-kuka
description: HER goal strategies on IPG, Kuka (paper Fig. 8)
base: {env: kuka, algo: ipg, seeds: 5, seasons: 35}
grid:
  her: [none, success, final, future, success-F, final-F, future-F]
