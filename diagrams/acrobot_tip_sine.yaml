# The paper's Fig. 2, second case: theta_d(t) = 1 + 0.5 sin(4 t). The tip angle is tracked, but
# in our model both links spin (the paper reports no spin), which makes the full 10 s slow.
name: acrobot_tip_sine
description: "Fig. 2: Acrobot tip-angle tracking, theta_d = 1 + 0.5 sin 4t"
experiment: !TaskTrackingExperiment
  model: acrobot
  task: tip_angle
  setpoint: {offset: 1.0, amplitude: 0.5, frequency: 4.0}
  duration: 10.0
