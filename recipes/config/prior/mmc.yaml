# Analytic manipulability maximiser (bcf_trl.priors.manipulation.ManipulabilityController).
name: mmc
sigma_d: 0.5            # std floor of the prior (action units)
sigma_model: 0.01       # m, goal-position sensing noise the Monte-Carlo prior assumes
options:
  gain: 2.0             # 1/s, position-based servoing gain
  max_ee_speed: 0.25    # m/s, cap on the commanded flange speed
  keepout_radius: 0.25  # m, the servo path goes around the base column inside this radius
  manipulability_gain: 20.0  # null-space gain on grad sqrt(det(J J^T))
  joint_limit_gain: 1.0      # null-space gain on the joint-centring gradient
  damping: 1.0e-4       # m^2, damping of the position pseudo-inverse
  limit_margin: 0.05    # rad kept from the joint limits
  noise_keys: [goal_pos]
