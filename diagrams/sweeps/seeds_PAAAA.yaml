# Success of the tuned planner on PAAAA over seeds 0-19: plan, then Drake's re-simulation.
#   tspfl sweep diagrams/sweeps/seeds_PAAAA.yaml                 # local cluster, one process per core
#   tspfl sweep diagrams/sweeps/seeds_PAAAA.yaml --scheduler tcp://HOST:8786
#   tspfl sweep --report out/sweep_seeds_PAAAA                   # the table and figures again
name: seeds_PAAAA
description: PAAAA swing-up, tuned preset, seeds 0-19, verified by Drake's re-simulation.
patterns: [PAAAA]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
planner:
  preset: tuned
