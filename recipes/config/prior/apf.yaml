# Artificial potential fields on the laser (bcf_trl.priors.navigation.APFController).
name: apf
sigma_d: 0.5          # floor of the prior's std, in action units
sigma_model: 0.05     # m, laser noise the Monte-Carlo prior assumes
options:
  attractive_gain: 1.0
  repulsive_gain: 0.5
  influence: 1.0
  vortex_gain: 1.0
  heading_gain: 1.5
  linear_gain: 1.0
  stop_distance: 0.05
  slow_distance: 0.6
  goal_slow_radius: 0.8
  blocked_margin: 0.15
  follow_weight: 1.0
  wall_side_weight: 2.0
  goal_side_weight: 0.5
  open_side_weight: 0.3
  hysteresis: 0.3       # weight of the previous turn (sensors.prev_action) in the side vote
