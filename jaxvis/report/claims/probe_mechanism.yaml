# The paper's algorithm and HER claims (kuka.yaml), asked on the probe task with a goal image,
# ImageReachGoalEasy, where the desired goal HER pairs with every state is the goal image
# (docs/protocol.md §10, §17): the mechanism study of the sweep probe_mechanism
# (jaxvis/sweeps/configs/probe_mechanism.yaml). Tested by
#     jaxvis report docs/runs/probe_mechanism/* --claims probe_mechanism
# (in a checkout also experiments/claims_probe.yaml).
# The paper made these claims on Kuka; here they ask whether the mechanism they credit works
# on a task built for it. Its Kuka gaps are no figure for this task, so no claim here has a
# reported_gap (kuka.yaml) and none gets a TOST.
metric: train_cumulative  # the last season's cumulative training success (mean_season_score)
# Secondary, tested as the primary is and Holm-adjusted with it: the mean season_score of the
# last 5 seasons (95-99), chosen after the study's primary results were in and written here
# before its secondary was computed, as for the Kuka headline. The validation score is
# descriptive (table.md).
secondary: season_last5
claims:
  - claim: "IPG+HER (future) beats IPG on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg+her future
    worse: ipg
    source: "Sec. IV-B, Fig. 4 (on Kuka)"
  - claim: "IPG beats PPO on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg
    worse: ppo
    source: "Sec. IV-B, Fig. 4 (on Kuka)"
  - claim: "IPG beats SAC on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg
    worse: sac
    source: "Sec. IV-B, Fig. 4 (on Kuka)"
  - claim: "HER future beats HER final on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg+her future
    worse: ipg+her final
    source: "Sec. IV-D, Fig. 8 (on Kuka)"
  - claim: "HER future beats HER success on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg+her future
    worse: ipg+her success
    source: "Sec. IV-D, Fig. 8 (on Kuka)"
  - claim: "Feature-distance HER (future-F, paper threshold) beats future on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg+her future-F
    worse: ipg+her future
    source: "Sec. IV-D, Fig. 8 (on Kuka)"
  - claim: "Feature-distance HER (future-F, scale-free threshold) beats future on the probe"
    env: jaxvis/ImageReachGoalEasy-v0
    better: ipg+her future-F median
    worse: ipg+her future
    source: "jaxvis's her_threshold_scale=median (docs/protocol.md §10)"
