# The paper's claims as ordered pairs "better beats worse", tested by
#     jaxvis report RUN_DIR... --claims kuka      # in a checkout also experiments/claims.yaml
# which writes claims.md: per claim and metric the difference of means (better - worse) with
# its 95 % Welch interval, P(better > worse), the seeds per side, the minimum detectable
# difference at those seeds, the seeds a side that would detect the paper's gap, and a verdict
# from the Welch test of no difference and the TOST at the paper's gap, all Holm-adjusted in
# one family over the claims that have data (docs/protocol.md §17). A claim whose methods are
# not among the run directories given reads "no data" and does not count in the Holm family.
#
# reported_gap (optional): the paper's better - worse on the primary metric, the difference of
# its cumulative training success at season 35 (PPO 0.41, IPG 0.49, IPG+HER future 0.52,
# IPG+HER future+Luong-2 0.53: the --reported figures, about 52, 63, 66 and 68 successes of 128
# episodes a season in the original's Fig. 4 plots). It is the margin of the TOST on both
# metrics: a cumulative score is a mean of season scores, so a cumulative gap of that size
# needs a mean season gap of that size. A claim without it (the paper gives no figure, or the
# claim is one of no difference) gets no TOST.
#
# better / worse: a method label (plot.py's default label, algo[+her MODE][+ATTENTION-ARCH]
# [+stackN][+lstm], or a --labels label) or a list of accepted labels; env: an env id or a
# run.py alias. source: the section and figure of the paper ("Benchmarking of Deep RL
# Algorithms for Vision-based Robotics"; Sec. IV is "Experiments"), quoted above each group;
# docs/protocol.md §17 lists the same claims.
#
# The paper draws no conclusion on PPO against SAC, so there is no such claim. "Stacking alone
# does not help" (Fig. 9) is a claim of no difference: it is written as stack 7 beats stack 1,
# and the paper expects that pair NOT to be supported: there read the bound X of
# "not resolved (better - worse < X at 95 %)" as how large a gain the runs still allow.
# Sec. IV-B, Fig. 5 gives every Racecar method about -106 return: no gap to test there.
metric: train_cumulative  # primary: the last season's cumulative training success (mean_season_score)
# Secondary, tested as the primary is and Holm-adjusted with it: the mean season_score of the
# last 5 seasons (15-19 of a 20-season run), training success not diluted by the first seasons
# as the cumulative is. Chosen after the Kuka headline's primary results were in (on an
# outside re-analysis) and written here before its secondary was computed; registered in
# advance for every later study. The validation score is no metric here: its 10 episodes a
# season are descriptive (binomial SD about 0.16 a season); table.md gives it per method.
secondary: season_last5
claims:
  # Sec. IV-B, Fig. 4 (Kuka): "IPG provides superior performance compared to SAC and PPO. The
  # HER variant of IPG, called, IPG+HER provides better performance compared to IPG. [...] the
  # performance can be improved further by using attention layers."
  - claim: "IPG beats PPO on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg
    worse: ppo
    reported_gap: 0.08  # IPG 0.49 - PPO 0.41
    source: "Sec. IV-B, Fig. 4"
  - claim: "IPG beats SAC on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg
    worse: sac
    source: "Sec. IV-B, Fig. 4"
  - claim: "IPG+HER (future) beats IPG on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future
    worse: ipg
    reported_gap: 0.03  # IPG+HER future 0.52 - IPG 0.49
    source: "Sec. IV-B, Fig. 4; Sec. IV-D, Fig. 8 (HER 'none' baseline)"
  - claim: "Attention (Luong-2) improves IPG+HER on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+luong-2
    worse: ipg+her future
    reported_gap: 0.01  # IPG+HER future+Luong-2 0.53 - IPG+HER future 0.52
    source: "Sec. IV-B, Fig. 4; Sec. IV-C, Fig. 6"
  # Sec. IV-C, Fig. 6: "the architectures 'Luong:2', 'Bahdanau:0', 'Bahdanau:2' provide
  # considerable improvement over the base algorithm (IPG-HER)" on Kuka.
  - claim: "Attention (Bahdanau-0) improves IPG+HER on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+bahdanau-0
    worse: ipg+her future
    source: "Sec. IV-C, Fig. 6"
  - claim: "Attention (Bahdanau-2) improves IPG+HER on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+bahdanau-2
    worse: ipg+her future
    source: "Sec. IV-C, Fig. 6"
  # Sec. IV-D, Fig. 8: "the 'future' strategy provides superior performance compared to other
  # strategies. Further improvement is obtained when the extracted features are used for
  # computing the intermediate rewards" ('F').
  - claim: "HER future beats HER success on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future
    worse: ipg+her success
    source: "Sec. IV-D, Fig. 8"
  - claim: "HER future beats HER final on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future
    worse: ipg+her final
    source: "Sec. IV-D, Fig. 8"
  - claim: "Feature-distance HER (future-F) beats future on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future-F
    worse: ipg+her future
    source: "Sec. IV-D, Fig. 8"
  # Sec. IV-E, Fig. 9 (IPG+HER future, Luong-0, stack 7): "stacking itself does not improve the
  # learning performance [...] However it improves the learning performance when used along
  # with attention and/or LSTM layers. The best performance is obtained when LSTM, Attention
  # and Stacking are used together."
  - claim: "Stacking 7 frames alone helps IPG+HER on Kuka (the paper: it does not)"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+stack7
    worse: ipg+her future
    source: "Sec. IV-E, Fig. 9 (blue vs brown)"
  - claim: "With 7 stacked frames, attention (Luong-0) helps on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+luong-0+stack7
    worse: ipg+her future+stack7
    source: "Sec. IV-E, Fig. 9"
  - claim: "With 7 stacked frames, the CNN-LSTM helps on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+stack7+lstm
    worse: ipg+her future+stack7
    source: "Sec. IV-E, Fig. 9"
  - claim: "Stacking + attention + LSTM beats stacking + attention on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+luong-0+stack7+lstm
    worse: ipg+her future+luong-0+stack7
    source: "Sec. IV-E, Fig. 9 ('best performance')"
  - claim: "Stacking + attention + LSTM beats stacking + LSTM on Kuka"
    env: jaxvis/KukaDiverseObject-v0
    better: ipg+her future+luong-0+stack7+lstm
    worse: ipg+her future+stack7+lstm
    source: "Sec. IV-E, Fig. 9 ('best performance')"
  # Sec. IV-B, Fig. 5 (Racecar, 40x40 images): "The results are consistent for both the example
  # problems."
  - claim: "IPG beats PPO on Racecar"
    env: jaxvis/RacecarZED40-v0
    better: ipg
    worse: ppo
    source: "Sec. IV-B, Fig. 5"
  - claim: "IPG beats SAC on Racecar"
    env: jaxvis/RacecarZED40-v0
    better: ipg
    worse: sac
    source: "Sec. IV-B, Fig. 5"
  - claim: "IPG+HER (future) beats IPG on Racecar"
    env: jaxvis/RacecarZED40-v0
    better: ipg+her future
    worse: ipg
    source: "Sec. IV-B, Fig. 5"
  - claim: "Attention (Luong-2) improves IPG+HER on Racecar"
    env: jaxvis/RacecarZED40-v0
    better: ipg+her future+luong-2
    worse: ipg+her future
    source: "Sec. IV-B, Fig. 5"
