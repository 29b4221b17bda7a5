# Proportional controller on the goal's polar coordinates (bcf_trl.priors.navigation.PController).
name: p
sigma_d: 0.5
sigma_model: 0.05     # noise on goal_polar (m, rad) the Monte-Carlo prior assumes
options:
  linear_gain: 0.5
  angular_gain: 1.5
