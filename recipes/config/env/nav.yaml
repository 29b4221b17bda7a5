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
# Arena switch during training (the safety-aware experiment): after the first collected batch that reaches
# switch_arena_at_frames, training episodes are drawn from switch_arena_file (a path / shipped name / list, as
# arena_file) and every world starts a new episode there. The training-time evaluations switch with it: from that
# frame on (the evaluation at that frame count included) they measure the new arenas. metrics.csv gets
# train/arena_switched (0 before, 1 from the switch on); a resumed run re-applies the switch. Needs
# collector.workers=1. The recipes that rebuild the env from a checkpoint (evaluate, view, deploy) use arena_file.
switch_arena_at_frames: null # frames; null: never. Both or neither of the two are set
switch_arena_file: null
