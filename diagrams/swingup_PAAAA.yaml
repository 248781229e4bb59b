# The paper's Sec. VI swing-up of the PAAAA pendulum (Figs. 4, 6, 7). Plan in the COM task space
# with the "catch" preset (tuned, plus a goal inside the upright LQR's region of attraction;
# restarts over the next seeds), track the plan with TS-PFL (task PD on the COM angle and
# length, the plan's joint motion as Theorem 2's null-space task), then switch to the upright
# LQR when the plan ends.
name: swingup_PAAAA
description: "PAAAA swing-up: plan, track with TS-PFL, catch with LQR"
experiment: !SwingupExperiment
  pattern: PAAAA
  preset: catch
  seed: 0
  restarts: 4
  mode: task
  balance: true
  hold: 3.0
record: {publish_period: 0.01, plots: true}
