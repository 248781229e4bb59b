# The paper's Sec. VI swing-up of the PAPAP pendulum (three passive joints). Plan in the COM
# task space with the "papap" preset (diversity pruning with K = 12, a COM-height term in the
# metric, accurate re-integration of the kept leaves), track
# the plan with TS-PFL, then switch to the upright LQR when the plan ends. The catch fails:
# with passive joints the 2 N m LQR holds only offsets of about 0.02 rad (swingup_PAPAP_tvlqr.yaml
# bridges the tail to upright first and stays up).
name: swingup_PAPAP
description: "PAPAP swing-up: plan (papap preset), track with TS-PFL, try the LQR catch"
experiment: !SwingupExperiment
  pattern: PAPAP
  preset: papap
  seed: 0
  restarts: 4
  mode: task
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
