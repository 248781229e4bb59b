# LittleDog's bound, as far as the sagittal template takes it (the paper's next step: a bounding
# gait). A rocking gait on flat ground with no flight phase: a weight shift onto the back feet
# and a lift that carries the front feet `reach` ahead (the step-up's rear-up on flat ground,
# Theorem 2's null space placing the foot), the front feet set down; then the same on the front
# feet, planned in the mirrored template, carrying the back feet forward. Each half starts from
# where the 3-D 12-DoF LittleDog stands (contact, effort limits).
name: littledog_bound
description: "LittleDog rocks forward: lifts on the back feet, then on the front feet"
experiment: !LittleDogBoundExperiment
  seed: 0
  strides: 3
  reach: 0.02
record: {plots: true}
