# The paper's Fig. 2 (Sec. IV): task-space PFL of the Acrobot's tip angle, no planning, torque
# unconstrained. theta_d(t) = 1 rad; the tip angle is tracked and the first link oscillates.
name: acrobot_tip
description: "Fig. 2: Acrobot tip-angle tracking, theta_d = 1 rad"
experiment: !TaskTrackingExperiment
  model: acrobot
  task: tip_angle
  setpoint: {offset: 1.0, amplitude: 0.0, frequency: 0.0}
  kp: 25.0
  kd: 10.0
  initial_state: [0.1, 0.1, 0.0, 0.0]
  duration: 10.0
