# The PAAAA swing-up of swingup_PAAAA.yaml, polished: its search plan (the same planner
# settings) becomes the initial guess of Drake's DirectCollocation + SNOPT (effort + duration
# cost, the same torque and joint limits) into the upright equilibrium at rest. The polished
# plan is verified knot interval by knot interval in Drake's Simulator (its open-loop replay
# would diverge at the unstable upright end), tracked by the time-varying LQR along the
# collocation, and held by the upright LQR. If the polish fails or does not verify, the search
# plan is tracked and report.json's polish block says why.
name: swingup_PAAAA_polish
description: "PAAAA swing-up: search, polish with DirectCollocation, track with TVLQR, hold with LQR"
experiment: !SwingupExperiment
  pattern: PAAAA
  preset: catch
  seed: 0
  restarts: 4
  mode: tvlqr
  balance: true
  hold: 3.0
  polish:
    enabled: true
    time_weight: 1.0  # knot_spacing and tail_s unset: chosen from the plan (0.45 s, 0.5 s here)
record: {publish_period: 0.01, plots: true}
