# LittleDog climbs the tallest step it is made for (0.12 m, the height its front feet clear when
# it rears up), as littledog_step.yaml does at 0.08 m. At this height the front feet must be
# carried farther over the edge and the robot may fall onto them faster, so three settings of the
# step-up's config differ from the defaults (`settings:`, any `part.field` of StepUpConfig):
# the plan may end with the COM turning at up to 3 rad/s instead of 2, the landing point is 8 cm
# past the edge instead of 4, and the body shift accepts targets where the template's front shin
# capsule overlaps the step's top by up to 5 mm (it lies nearly flat across the top; on the 3-D
# robot the shin then rests on it).
name: littledog_step_tall
description: "LittleDog rears up, puts its front feet on a 0.12 m step and shifts its body onto them"
experiment: !LittleDogStepExperiment
  seed: 0
  height: 0.12
  x_edge: 0.26
  body_shift: true
  hold: 0.5
  settings:
    step_goal.goal_com_rate: 3.0
    step_goal.land_offset: 0.08
    body_shift.shin_clearance: -0.005
record: {plots: true}
