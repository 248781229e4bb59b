# PAAAA swing-up executed by a position-controlled robot: PD on the actuated joints along the
# plan's joint trajectory plus the plan's feedforward torque; LQR catch at the top.
name: swingup_PAAAA_joint
description: "PAAAA swing-up: joint-space PD + feedforward"
experiment: !SwingupExperiment
  pattern: PAAAA
  mode: joint
  kp: [50.0]
  kd: [5.0]
