env:
  name: nav
  arena_file: null
  batch_size: []
  device: cpu
  max_episode_steps: 500
  control_dt: 0.1
  max_linear_velocity: 0.5
  max_angular_velocity: 1.5
  robot_radius: 0.3
  goal_radius: 0.5
  laser_beams: 60
  laser_range: 1.5
  laser_noise: 0.01
  laser_bins: 15
  laser_height: 0.15
  max_substep_travel: 0.008
  grid_resolution: 0.1
  switch_arena_at_frames: null
  switch_arena_file: null
prior:
  name: apf
  sigma_d: 0.5
  sigma_model: 0.05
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
    hysteresis: 0.3
seed: 2
device: cpu
threads: 1
resume: false
trust_checkpoint: false
skip_finished: false
progress: false
plot: true
members: 10
sigma_d: 0.5
sigma_model: 0.05
mc_samples: 32
prior_space: atanh_mean
fusion: product
policy_spread: mixture
share_reduce: none
ood_gate: null
deployment:
  fusion: null
  share_reduce: null
  ood_gate: null
  novelty_gate: null
  calibration_episodes: 20
  calibration_seed: 1000
share_gate: null
network:
  actor_hidden:
  - 256
  - 256
  critic_hidden:
  - 256
  - 256
  prior_fn_scale: null
  critic_layer_norm: false
optim:
  batch_size: 100
  utd: 1.0
  lr: 0.001
  gamma: 0.99
  polyak: 0.995
  alpha_init: 1.0
  fixed_alpha: false
  target_entropy: -7.0
  bc_weight: 0.4
  bc_schedule: []
  n_steps: 10
  warmup_frames: 1000
  random_frames: 0
  loss_function: l2
  precision: fp32
  loop_critics: false
  compile: false
  cudagraphs: false
buffer:
  size: 1000000
  memmap: false
  device: null
collector:
  total_frames: 20000
  frames_per_batch: 100
  env_batch: 1
  workers: 1
eval:
  every_frames: 5000
  episodes: 20
  seed: 12345
  modes:
  - policy
  - bcf
  - prior
  critic_diagnostics: true
checkpoint_every: 5000
snapshot_at_frames: []
logger:
  backend: csv
  every_frames: 500
  experiment: null
algo:
  name: bcf
  members: 10
  bc_weight: 0.4
  random_frames: 0
  eval_modes:
  - policy
  - bcf
  - prior
