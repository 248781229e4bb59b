# Drake's cart-pole (drake/examples/multibody/cart_pole/cart_pole.sdf: a 10 kg cart on a slider,
# a 1 kg point mass on a 0.5 m pole; the file's effort limit is 0, i.e. none) at 30 N on the
# cart. 30 N (0.3 g on the cart) is the smallest round force limit at which the default search
# (65 steps of 0.15 s) swings the pole up with the cart inside its ±1 m box (SwingupGoal.cart_box)
# for every seed tried; at 20 N the pole gets no closer than about 0.85 rad from upright within
# the depth limit. Plan in the collocated task (the cart's position), bridge the tail into the
# upright equilibrium (the cart anywhere in its box, at rest), TVLQR along plan + tail, then the
# LQR holds the pole up (and brings the cart back to 0) for 10 s.
name: drake_cart_pole
description: "Drake's cart_pole.sdf at 30 N: plan, bridge, TVLQR, LQR catch, 10 s upright"
experiment: !SwingupExperiment
  model: {file: "package://drake/examples/multibody/cart_pole/cart_pole.sdf", torque_limit: 30.0}
  seed: 0
  restarts: 4
  mode: tvlqr
  finish: bridge
  balance: true
  hold: 10.0
record: {publish_period: 0.01, plots: true}
