# Franka Panda maximum-manipulability reacher (bcf_trl.envs.panda.PandaReachEnv).
name: panda
batch_size: []
device: cpu
max_episode_steps: 200        # 10 s at control_dt; the paper's 1000 steps cost 5x the frames
control_dt: 0.05              # s
goal_threshold: 0.05          # m, flange-to-goal distance counted as reached
goal_region:                  # base frame, metres; the paper's training region (+x half)
  x: [0.3, 0.6]
  y: [-0.4, 0.4]
  z: [0.15, 0.6]
velocity_cap: 1.0             # rad/s that action 1 means on every joint (null: the Panda's limits, 2.175-2.61);
                              # the paper's code commands [-1, 1] rad/s. At the limits, the fused exploration
                              # noise moves the flange cm a step, and training spends a quarter as many steps
                              # at the goal (docs/RESULTS.md, "The reacher's action scale")
init_spread: 1.0             # rad around the ready pose (null: the whole range)
init_joint_margin: 0.2        # rad kept from each joint limit at reset
init_table_clearance: 0.05    # m kept between every link and the table at reset
init_max_tries: 10000         # rejection-sampling budget per reset
goal_manipulability_weight: 10.0 # reward inside the goal: 1 + w * manipulability, as the paper's code (its text: 0,
                              # which leaves the hold, most of an episode, without a manipulability term)
