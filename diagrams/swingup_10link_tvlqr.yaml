# A 10-link chain (P + 9A: passive base, nine actuated joints) swung up and caught at the top.
# The paper's search is claimed invariant to the number of links; with the torque limit scaled
# to equal authority, 2 (10/5)^2 = 8 N m, the "long" preset (diversity pruning, K = 6, a
# stronger straightness penalty) plans the swing-up in the COM task space, the plan's tail is
# re-optimized into the upright equilibrium at rest (finish: bridge, DirectCollocation + SNOPT),
# plan + tail are tracked by the time-varying LQR and the upright LQR holds the chain.
name: swingup_10link_tvlqr
description: "10-link P+9A swing-up at 8 N m: plan (long), bridge, TVLQR, LQR catch"
experiment: !SwingupExperiment
  pattern: PAAAAAAAAA
  torque_limit: 8.0
  preset: long
  seed: 1
  restarts: 4
  mode: tvlqr
  finish: bridge
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
