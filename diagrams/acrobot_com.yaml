# The paper's Sec. IV: the COM angle as the Acrobot's task output. The paper reports excessive
# torques and a spinning actuated joint; so do we.
name: acrobot_com
description: "Sec. IV: Acrobot COM-angle tracking (spins)"
experiment: !TaskTrackingExperiment
  model: acrobot
  task: com_angle
  setpoint: {offset: 1.0}
  duration: 3.0
