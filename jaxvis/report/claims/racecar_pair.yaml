# The second evidence round on Racecar40 (jaxvis/sweeps/configs/racecar_pair.yaml), tested by
#     jaxvis report sweeps/racecar-pair/{ppo,ipg} --claims racecar_pair
# Written on 2026-12-24, before any block of the study had run: claims, metrics and the
# secondary are registered in advance. The format is claims/kuka.yaml's. On Racecar the
# season score is the mean episode return (negative: minus the car's distance to the ball
# per step, over 20 steps), so "beats" means a higher (less negative) return.
#
# Sec. IV-B, Fig. 5: "the results are consistent for both problems": the Kuka ordering
# (IPG beats PPO) should hold on Racecar. The paper gives no Racecar figure to take as a gap,
# so the claim gets no TOST.
metric: train_cumulative
secondary: season_last5
claims:
  - claim: "IPG beats PPO on Racecar (the Kuka ordering holds)"
    env: jaxvis/RacecarZED40-v0
    better: ipg
    worse: ppo
    source: "Sec. IV-B, Fig. 5"
