# littledog_step.yaml planned with rolling back feet: the sagittal template's back-foot joint
# rolls on the ground (a sphere foot, the joint point moving foot_radius per radian) instead of
# turning about a fixed pivot, as the 3-D robot's back feet do. The template then predicts the
# 3-D robot's passive acceleration to within about 0.5 % instead of 15-17 %, and the 3-D robot
# ends the rear-up about 0.01-0.02 rad off the plan's passive angle instead of 0.07-0.08 (docs/
# littledog.md, "The back feet roll"). Two run settings go with it (`settings:`, any
# `part.field` of StepUpConfig): the back legs' servo damping is 1.5 N m s/rad instead of 3,
# and the front feet reach down to the top in 0.1 s instead of 0.05.
name: littledog_step_rolling
description: "LittleDog climbs the 0.08 m step with a plan made for rolling back feet"
experiment: !LittleDogStepExperiment
  seed: 0
  height: 0.08
  x_edge: 0.24
  body_shift: true
  hold: 0.5
  rolling_feet: true
  settings:
    execution.pd_kd: 1.5
    drop.reach: 0.1
record: {plots: true}
