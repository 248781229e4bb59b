# PAPAP swing-up tracked by the plan's own sampled time-varying LQR (mode: gains: every 0.03 s,
# designed in milliseconds from the planner's kernel) on a simulated plant whose links are 5 %
# heavier than the controller's model. Open loop or with task-space PD this plan leaves its
# knots by radians; the gains keep it within 0.05 rad of every knot and end it in the COM goal.
# No catch: the plan ends in the goal still moving, beyond the upright LQR's reach
# (swingup_PAPAP_tvlqr.yaml bridges its tail into the upright equilibrium first).
name: swingup_PAPAP_gains
description: "PAPAP swing-up (papap), its own sampled TVLQR through 5 % mass error"
experiment: !SwingupExperiment
  pattern: PAPAP
  preset: papap
  seed: 0
  restarts: 4
  mode: gains
  balance: false
  hold: 0.5
  perturbation: {mass_scale: 1.05}
record: {publish_period: 0.01, plots: true}
