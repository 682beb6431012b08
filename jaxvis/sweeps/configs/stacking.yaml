# Paper Fig. 9: frame stacks on IPG+HER future, Kuka, alone and with attention (Luong-0, the
# figure's setting) and the CNN-LSTM torso.
# Memory: measured before 2026-12-24, stack7 needed --seed-block 2 or less (19.6 GB at 2
# seeds) and stack7-luong0-lstm did not fit at any seed count (killed at 23.4 GB with 1
# seed); since the update's programs were cut down it runs 1 seed in 6.1 GB (main process);
# seeds per process for stack 7 are not measured again yet. benchmarks/README.md,
# Calibration.
name: stacking-kuka
description: stack 1 vs 7, with and without attention and LSTM, IPG+HER future (paper Fig. 9)
base: {env: kuka, algo: ipg, her: future, seeds: 5, seasons: 35}
points:
  - {name: stack1, stack: 1}
  - {name: stack7, stack: 7}
  - {name: stack1-luong0, stack: 1, attention: luong, arch: 0}
  - {name: stack7-luong0, stack: 7, attention: luong, arch: 0}
  - {name: stack7-lstm, stack: 7, lstm: true}
  - {name: stack7-luong0-lstm, stack: 7, attention: luong, arch: 0, lstm: true}
