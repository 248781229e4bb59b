# Drake's own Acrobot (drake/examples/acrobot/Acrobot.urdf: base_link welded to the world,
# continuous joints with damping 0.1, no effort limit in the file) at 8 N m on the elbow. Plan
# in the collocated task (the elbow angle; one actuator cannot command two task outputs) with
# the "model" preset, bridge the plan's tail into the upright equilibrium (DirectCollocation +
# SNOPT), track plan + tail with the time-varying LQR, then hold upright with the LQR for 10 s.
name: drake_acrobot
description: "Drake's Acrobot.urdf at 8 N m: plan, bridge, TVLQR, LQR catch, 10 s upright"
experiment: !SwingupExperiment
  model: {file: "package://drake/examples/acrobot/Acrobot.urdf", torque_limit: 8.0}
  seed: 0
  restarts: 4
  mode: tvlqr
  finish: bridge
  balance: true
  hold: 10.0
record: {publish_period: 0.01, plots: true}
