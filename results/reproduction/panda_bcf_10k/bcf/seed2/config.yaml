env:
  name: panda
  batch_size: []
  device: cpu
  max_episode_steps: 200
  control_dt: 0.05
  goal_threshold: 0.05
  goal_region:
    x:
    - 0.3
    - 0.6
    'y':
    - -0.4
    - 0.4
    z:
    - 0.15
    - 0.6
  velocity_cap: 1.0
  init_spread: 1.0
  init_joint_margin: 0.2
  init_table_clearance: 0.05
  init_max_tries: 10000
  goal_manipulability_weight: 10.0
prior:
  name: rrmc
  sigma_d: 0.5
  sigma_model: 0.01
  options:
    gain: 2.0
    max_ee_speed: 0.25
    keepout_radius: 0.25
    solver: daqp
    closed_form: true
    damping: 0.0001
    limit_margin: 0.05
    noise_keys:
    - goal_pos
seed: 2
device: cpu
threads: 1
resume: false
trust_checkpoint: false
skip_finished: false
progress: false
plot: false
members: 10
sigma_d: 0.5
sigma_model: 0.01
mc_samples: 32
prior_space: atanh_mean
fusion: product
policy_spread: mixture
share_reduce: none
ood_gate: null
deployment:
  fusion: blend
  share_reduce: pooled
  ood_gate:
  - 0.9
  - 0.99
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
  lr: 0.0003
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
  total_frames: 10000
  frames_per_batch: 100
  env_batch: 1
  workers: 1
eval:
  every_frames: 2500
  episodes: 20
  seed: 12345
  modes:
  - policy
  - bcf
  - prior
  critic_diagnostics: true
checkpoint_every: 2500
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
