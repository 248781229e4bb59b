# LittleDog climbs a step (the paper's motivation for the rear-up: "to place its front legs on
# very high obstacles"). Weight shift on four feet; a rear-up planned in the sagittal PAAAA
# template with Theorem 2's null space carrying the front foot up, over the step's edge and down
# to just above its top (nothing of the template may enter the step); the front feet set down on
# the top and held; the body shifted forward over the edge on four feet. Executed on the 3-D
# 12-DoF LittleDog with the step in the scene (contact, effort limits).
name: littledog_step
description: "LittleDog rears up, puts its front feet on a step and shifts its body onto them"
experiment: !LittleDogStepExperiment
  seed: 0
  height: 0.08
  x_edge: 0.24
  body_shift: true
  hold: 0.5
record: {plots: true}
