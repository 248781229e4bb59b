# PAPAA swing-up caught at the top. Plan in the COM task space ("diverse" preset: diversity
# pruning, K = 6), re-optimize the plan's last second or so into the upright equilibrium at rest
# (finish: bridge; Drake's DirectCollocation + SNOPT from the plan's state, the plan's tail as
# the initial guess, 90 % of the torque limit), track plan + tail with a time-varying LQR
# (Drake's FiniteHorizonLinearQuadraticRegulator along that nominal, final cost the upright
# LQR's), then switch to the upright LQR where the tail ends. Without the bridge the LQR holds
# the PAPAA plan's end only briefly; with it, for the whole hold (also with heavier links).
name: swingup_PAPAA_tvlqr
description: "PAPAA swing-up: plan (diverse), bridge the tail to upright, TVLQR, LQR catch"
experiment: !SwingupExperiment
  pattern: PAPAA
  preset: diverse
  seed: 0
  restarts: 4
  mode: tvlqr
  finish: bridge
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
