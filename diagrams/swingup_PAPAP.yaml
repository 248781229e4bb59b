# The paper's Sec. VI swing-up of the PAPAP pendulum (Figs. 4, 6, 7). Plan in the COM task space
# (tuned preset, restarts over the next seeds), track the plan with TS-PFL (task PD on the COM
# angle and length, the plan's joint motion as Theorem 2's null-space task), then switch to the
# upright LQR when the plan ends. The "catch" preset finds no PAPAP plan: with two or more
# passive joints the 2 N m LQR holds only offsets of about 0.02 rad, so this catch fails.
name: swingup_PAPAP
description: "PAPAP swing-up: plan, track with TS-PFL, try the LQR catch"
experiment: !SwingupExperiment
  pattern: PAPAP
  preset: tuned
  seed: 0
  restarts: 4
  mode: task
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
