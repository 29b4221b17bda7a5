# Bayesian Controller Fusion on top of ensemble SAC (DESIGN §2). Every
# hyper-parameter of the method lives here; override any of them from the
# command line, e.g. `python recipes/bcf_sac.py env=panda members=5 sigma_d=0.8`.
defaults:
  - env: nav
  - algo: bcf
  - prior: ${env}          # the task's default prior: prior/nav.yaml -> apf, prior/panda.yaml -> rrmc
  - _self_

seed: 0
threads: 1                 # torch intra-op threads: the kernels are small (B = 100, 256 wide), and on a
                           # shared or busy machine a 2-thread parallel region stalls on a descheduled
                           # thread (benchmarks/ensemble_update.py: 8x slower under load)
resume: false              # continue from <run dir>/checkpoint.pt
progress: true             # tqdm bar
plot: true                 # deployment figures of the final evaluation in the run folder

# --- BCF (DESIGN §2)
members: 10                # M, ensemble size
sigma_d: ${prior.sigma_d}  # std floor of the control prior (action units), scalar or one per action
sigma_model: ${prior.sigma_model}  # sensor-noise std of the Monte-Carlo prior (sensor units)
mc_samples: 32             # N, Monte-Carlo samples of the prior
prior_space: atanh         # where the prior's Gaussian is fused with the policy (bcf_trl.fusion.prior_presquash_gaussian):
                           #   atanh: moments of atanh of the Monte-Carlo actions, sigma_d mapped by the delta method
                           #   delta: atanh of the mean action, its std (floored at sigma_d) / (1 - a^2)
                           #   atanh_mean: atanh of the mean action, std unchanged; raw: as the original code

network:
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  prior_fn_scale: null     # randomized prior functions: scale of a fixed random net per member

optim:
  batch_size: 100          # per member: each update draws [members, batch_size]
  utd: 0.25                # gradient updates per collected frame
  lr: 1.0e-3
  gamma: 0.99
  polyak: 0.995
  alpha_init: 1.0
  target_entropy: null     # of each member's tanh-Gaussian; null: -|A| (SAC's heuristic); the original code used -7 on nav
  n_steps: 1               # n-step TD targets (1: SAC's one-step target); cut at episode ends and batch ends
  warmup_frames: 1000      # frames collected before the first update
  loss_function: l2

buffer:
  size: 1000000
  memmap: false            # LazyMemmapStorage in the run folder instead of RAM

collector:
  total_frames: 12000
  frames_per_batch: 100
  env_batch: 1             # worlds stepped per collector call
  workers: 1               # > 1: MultiSyncCollector

eval:
  every_frames: 3000
  episodes: 10             # one batched world per episode
  seed: 12345              # the same evaluation episodes at every evaluation and for every mode
  modes: [policy, bcf, prior]
  critic_diagnostics: true # log Q against Monte-Carlo returns on the evaluation episodes (bcf_trl.diagnostics)

checkpoint_every: 3000     # frames; also written at exit and on SIGINT / SIGTERM

logger:
  backend: csv             # csv | tensorboard | wandb | none (metrics.csv is always written)
  every_frames: 500
  experiment: null

hydra:
  run:
    dir: runs/${env.name}/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${env.name}_${algo.name}_seed${seed}
  job:
    chdir: false
