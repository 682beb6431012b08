# Paper Fig. 6: attention type x combine architecture (Fig. 3) on IPG+HER future, stack 1,
# against IPG+HER future without attention.
name: attention-kuka
description: attention types and architectures on IPG+HER future, Kuka (paper Fig. 6)
base: {env: kuka, algo: ipg, her: future, stack: 1, seeds: 5, seasons: 35}
points:
  - {name: none, attention: none}
  - {name: luong0, attention: luong, arch: 0}
  - {name: luong1, attention: luong, arch: 1}
  - {name: luong2, attention: luong, arch: 2}
  - {name: luong3, attention: luong, arch: 3}
  - {name: bahdanau0, attention: bahdanau, arch: 0}
  - {name: bahdanau1, attention: bahdanau, arch: 1}
  - {name: bahdanau2, attention: bahdanau, arch: 2}
  - {name: bahdanau3, attention: bahdanau, arch: 3}
