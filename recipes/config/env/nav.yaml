# PointGoal navigation (bcf_trl.envs.navigation.NavigationEnv); every constructor option with its default.
name: nav
arena_file: null            # null: the five training arenas, one drawn per world at each reset; or a path / shipped name / list
batch_size: []
device: cpu
max_episode_steps: 500
control_dt: 0.1             # s per control step
max_linear_velocity: 0.5    # m/s at action 1
max_angular_velocity: 1.5   # rad/s at action 1
robot_radius: 0.3
goal_radius: 0.5
laser_beams: 60             # over 180 degrees
laser_range: 1.5
laser_noise: 0.01           # m, Gaussian
laser_bins: 15
laser_height: 0.15
max_substep_travel: 0.008   # m moved past the sensed clearance before it is sensed again: bounds collision depth below 1 cm
grid_resolution: 0.1        # m, A* grid of the SPL metric
