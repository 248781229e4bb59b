# Closed-loop execution by replanning (docs/execution.md): plan the AAAAA swing-up (catch preset),
# track it with TS-PFL, push every joint by 0.5 rad/s at t = 2.0 s, replan from the measured
# state whenever the COM leaves the tube around the plan, and hand over to the upright LQR at
# the top. report.json: upright_hold_s, final_hold_s, final_com_angle_error, replans and each
# search's wall seconds (simulated time stands still while it plans). Try
# `tspfl run diagrams/replan_AAAAA.yaml --mass-scale 1.1` or `--push 2.0:-0.5`.
name: replan_AAAAA
description: "AAAAA swing-up: plan, track with TS-PFL, replan after a push, catch with LQR"
experiment: !SwingupExperiment
  pattern: AAAAA
  preset: catch
  seed: 0
  restarts: 4
  mode: replan
  balance: true
  hold: 10.0
  replan: {tube_angle: 0.3, tube_distance: 0.1, budget_s: 10.0}
  perturbation:
    pushes: [{t: 2.0, dv: 0.5}]
record: {publish_period: 0.01, plots: true}
