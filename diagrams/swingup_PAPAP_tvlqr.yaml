# PAPAP (three passive joints) swing-up caught at the top. Plan with the "papap" preset, then
# re-optimize a long tail into the upright equilibrium at rest (finish: bridge: DirectCollocation
# + SNOPT from up to 35 intervals before the plan's end, a tail of up to 9 s on 61 knots, the
# full 2 N m), track plan + tail with the time-varying LQR and hold with the upright LQR. The
# PAPAA settings (a tail of at most 5 s from at most 21 intervals back) find no tail here.
name: swingup_PAPAP_tvlqr
description: "PAPAP swing-up: plan (papap), long bridge to upright, TVLQR, LQR catch"
experiment: !SwingupExperiment
  pattern: PAPAP
  preset: papap
  seed: 0
  restarts: 0
  mode: tvlqr
  finish: bridge
  bridge:
    lead_steps: [7, 14, 21, 28, 35]
    duration: [1.5, 9.0]
    samples: 61
    torque_fraction: 1.0
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
