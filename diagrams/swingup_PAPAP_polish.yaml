# PAPAP (three passive joints) swing-up, polished: the papap preset's search plan (seed 0, 9.6 s,
# riding the 2 N m limit) becomes the initial guess of Drake's DirectCollocation + SNOPT into the
# upright equilibrium at rest (effort + duration cost, the same limits; for a plan this chaotic
# the coarse stage uses 0.3 s knots, then 0.1 s). The polished plan (14.1 s, at most 1.03 N m)
# is verified knot interval by knot interval, tracked by the time-varying LQR along the
# collocation and held by the upright LQR. If the polish fails or does not verify, the search
# plan is tracked and report.json's polish block says why.
name: swingup_PAPAP_polish
description: "PAPAP swing-up: search, polish with DirectCollocation, track with TVLQR, hold with LQR"
experiment: !SwingupExperiment
  pattern: PAPAP
  preset: papap
  seed: 0
  restarts: 4
  mode: tvlqr
  balance: true
  hold: 3.0
  polish: {enabled: true}
record: {publish_period: 0.01, plots: true}
