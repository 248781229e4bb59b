# The paper's Sec. VII-C: LittleDog rears up on its hind legs. Planned with the task-space
# planner on the sagittal PAAAA template (back feet = the passive pivot, COM angle + length,
# Theorem 2's null space used for front-foot placement), executed on the 3-D 12-DoF LittleDog
# (underactuated's URDF, floating base, ground contact) with position-controlled joints.
name: littledog_rear
description: "Sec. VII-C: LittleDog rear-up, sagittal template -> 3-D robot with contact"
experiment: !LittleDogRearUpExperiment
  seed: 0
  foot_clearance: 0.10
  hold: 0.5
record: {plots: true}
