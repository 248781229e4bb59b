# Closed-loop execution by replanning (docs/execution.md): plan the PAPAP swing-up (papap
# preset), polish it into upright at rest (catch_plan) and track it with its time-varying LQR;
# push every joint by 0.5 rad/s at t = 2.0 s, re-optimize from the measured state whenever the
# COM leaves the 0.1 rad tube around the plan (DirectCollocation + SNOPT on the kernel, a new
# sampled TVLQR), and hand over to the upright LQR at the top. report.json: upright_hold_s,
# final_hold_s, final_com_angle_error, replans and each re-optimization's wall seconds
# (simulated time stands still while it runs). Try `--mass-scale 1.1` or `--push 2.0:-0.5`.
# Measured 2026-12-25: held upright 12.8 s after three re-optimizations of 1.3-1.4 s; with
# --mass-scale 1.1 after one of 1.9 s, with --push 2.0:-0.5 after one of 4.4 s. Replanning by
# search with task tracking (as replan_AAAAA.yaml) fell here: its searches from the pushed
# state find nothing. Measurement noise (perturbation: {noise: true}) still defeats
# this chain, with or without `estimator: {enabled: true}` (docs/known_limits.md).
name: replan_PAPAP
description: "PAPAP swing-up: plan, polish, track with TVLQR, re-optimize after a push, catch with LQR"
experiment: !SwingupExperiment
  pattern: PAPAP
  preset: papap
  seed: 0
  restarts: 4
  mode: replan
  balance: true
  hold: 10.0
  replan: {tracking: tvlqr, tube_angle: 0.1, tube_distance: 0.1, budget_s: 10.0}
  polish: {enabled: true}
  perturbation:
    pushes: [{t: 2.0, dv: 0.5}]
record: {publish_period: 0.01, plots: true}
