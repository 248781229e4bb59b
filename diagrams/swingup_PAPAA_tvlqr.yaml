# PAPAA swing-up executed by a time-varying LQR along the plan: plan in the COM task space with
# the "diverse" preset (diversity pruning, K = 6), design Drake's FiniteHorizonLinearQuadratic-
# Regulator on the plant along the plan (final cost: the upright LQR's cost-to-go), run it, then
# switch to the upright LQR when the plan ends. Where fixed-gain task tracking of a PAPAA plan
# fails with a 5 % mass error (2.1 rad off at the end), the TVLQR ends within 0.05 rad
# (benchmarks/bench_robustness.py). The catch still fails: the plan ends outside the upright
# LQR's small region of attraction for two passive joints.
name: swingup_PAPAA_tvlqr
description: "PAPAA swing-up: plan (diverse preset), track with time-varying LQR, try the catch"
experiment: !SwingupExperiment
  pattern: PAPAA
  preset: diverse
  seed: 0
  restarts: 4
  mode: tvlqr
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
