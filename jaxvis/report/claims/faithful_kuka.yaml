# The second evidence round's faithful pair (jaxvis/sweeps/configs/faithful_kuka.yaml:
# --preset original PPO and IPG, the headline's layout), tested by
#     jaxvis report sweeps/faithful-kuka/{ppo-original,ipg-original} \
#         sweeps/kuka-headline/{ppo,ipg} --labels "ppo original,ipg original,ppo,ipg" \
#         --claims faithful_kuka
# Written on 2026-12-24, before any block of the pair had finished: the claims, the metrics
# and the margins are registered in advance. The format is claims/kuka.yaml's.
#
# The question: can the original's code paths, which only its IPG had (the V-baseline and
# Q-critic broadcasts, no target network, the DPG gradient through Q's state input, the
# off-policy weight nu / 128, the missing /255 on each episode's first observation, sampled
# validation), produce the paper's IPG > PPO, which the corrected pair of the headline
# excludes (IPG - PPO < 0.012 cumulative)? The margin is the paper's gap, as in kuka.yaml.
# The decomposition claims compare each faithful method with its corrected counterpart of the
# headline; the paper reports no figure for them, so they get no TOST.
metric: train_cumulative
secondary: season_last5
claims:
  - claim: "With the original's code paths, IPG beats PPO on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg original
    worse: ppo original
    reported_gap: 0.08  # the paper's IPG 0.49 - PPO 0.41 (claims/kuka.yaml)
    source: "Sec. IV-B, Fig. 4"
  - claim: "The original's code paths raise IPG on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg original
    worse: ipg
    source: "jaxvis: docs/protocol.md §16 (the preset against the corrected defaults)"
  - claim: "The original's code paths raise PPO on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ppo original
    worse: ppo
    source: "jaxvis: docs/protocol.md §16 (the preset against the corrected defaults)"
