# Resolved-rate motion control through mink (bcf_trl.priors.manipulation.RRMCController).
name: rrmc
sigma_d: 0.5            # std floor of the prior (action units); the paper's ablation favours 0.5-1
sigma_model: 0.01       # m, goal-position sensing noise the Monte-Carlo prior assumes
options:
  gain: 2.0             # 1/s, position-based servoing gain
  max_ee_speed: 0.25    # m/s, cap on the commanded flange speed
  keepout_radius: 0.25  # m, the servo path goes around the base column inside this radius
  solver: daqp          # qpsolvers backend
  closed_form: true     # unconstrained samples in closed form (the QP's answer); false: mink's QP for every sample
  damping: 1.0e-4       # Levenberg-Marquardt damping of the IK QP
  limit_margin: 0.05    # rad kept from the joint limits
  noise_keys: [goal_pos]
