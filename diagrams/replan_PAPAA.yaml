# Closed-loop execution by replanning (docs/execution.md): plan the PAPAA swing-up (diverse preset),
# polish it into upright at rest (catch_plan) and track it with its time-varying LQR; push every
# joint by 0.5 rad/s at t = 2.0 s, re-optimize from the measured state whenever the COM leaves
# the tube around the plan (DirectCollocation + SNOPT, a new TVLQR), and hand over to the upright
# LQR at the top. report.json: upright_hold_s, final_hold_s, final_com_angle_error, replans and
# each re-optimization's wall seconds (simulated time stands still while it runs). Try
# `tspfl run diagrams/replan_PAPAA.yaml --mass-scale 1.1 --push 2.0:0.5`.
# Replanning by search with task tracking (replan: {tracking: task}, as replan_AAAAA.yaml) fell
# here, at nominal mass and at x1.1 (its searches from the pushed state find nothing); this way
# both held upright for 9.99 s, with one re-optimization of about 2.1 s (measured 2026-12-24).
name: replan_PAPAA
description: "PAPAA swing-up: plan, polish, track with TVLQR, re-optimize after a push, catch with LQR"
experiment: !SwingupExperiment
  pattern: PAPAA
  preset: diverse
  seed: 0
  restarts: 4
  mode: replan
  balance: true
  hold: 10.0
  replan: {tracking: tvlqr, tube_angle: 0.3, tube_distance: 0.1, budget_s: 10.0}
  polish: {enabled: true}
  perturbation:
    pushes: [{t: 2.0, dv: 0.5}]
record: {publish_period: 0.01, plots: true}
