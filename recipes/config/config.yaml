# Bayesian Controller Fusion on top of ensemble SAC (DESIGN §2), and the
# baselines of algo/ (algo=sac|residual|kl|corerl|mcf|ibrl|cheq). Every shared
# hyper-parameter lives here, each algorithm's own in algo/<name>.yaml; override any of them from the
# command line, e.g. `python recipes/bcf_sac.py env=panda members=5 sigma_d=0.8`.
defaults:
  - env: nav
  - prior: ${env}          # the task's default prior: prior/nav.yaml -> apf, prior/panda.yaml -> rrmc
  - _self_
  - optim_env: ${env}      # the task's own optim settings over the shared ones below (optim_env/panda.yaml: lr)
  - deployment_env: ${env} # how the task's BCF deploys, over the deployment block below (deployment_env/panda.yaml)
  - algo: bcf              # last: an algorithm whose paper or reference code trains otherwise sets its own optim.*
                           # in an `optim:` block of algo/<name>.yaml (`# @package _global_`; algo/sac.yaml), over both

seed: 0
device: auto               # auto | cpu | cuda | cuda:N: networks, losses, optimisers and the replay buffer
                           # (auto: cuda when a GPU is present, else cpu); the MuJoCo envs step on the CPU.
                           # config.yaml and eval.json hold the device chosen
threads: auto              # torch intra-op threads. auto: OMP_NUM_THREADS where it is set, else the cores this
                           # process may use (its CPU affinity: a SLURM job's cpus_per_task), or 1 for each of
                           # several jobs launched side by side
                           # (hydra/launcher=joblib with n_jobs != 1, recipes/compare.py --jobs > 1), since a
                           # 2-thread parallel region of two runs on two cores stalls on a descheduled thread
                           # (benchmarks/ensemble_update.py: 8x slower under load). config.yaml holds the number
resume: false              # continue from <run dir>/checkpoint.pt
trust_checkpoint: false    # true: unpickle any type in the checkpoint (resume, evaluate), not only tensors and
                           # containers; a file from elsewhere can then run code: only for a trusted legacy file
skip_finished: false       # a run folder that already holds eval.json is not trained again (its result is printed)
progress: true             # tqdm bar
plot: true                 # deployment figures of the final evaluation in the run folder

# --- BCF (DESIGN §2)
members: ${algo.members}   # M, ensemble size (algo/bcf.yaml: 10; the single-agent baselines: 1)
sigma_d: ${prior.sigma_d}  # std floor of the control prior (action units), scalar or one per action
sigma_model: ${prior.sigma_model}  # sensor-noise std of the Monte-Carlo prior (sensor units)
mc_samples: 32             # N, Monte-Carlo samples of the prior
prior_space: atanh_mean    # where the prior's Gaussian is fused with the policy (README, bcf_trl.priors.space.prior_presquash_gaussian):
                           #   atanh_mean: atanh of the mean action, its std (floored at sigma_d) used as is
                           #   atanh: moments of atanh of the Monte-Carlo actions, sigma_d mapped by the delta method
                           #   delta: atanh of the mean action, its floored std / (1 - a^2); raw: as the original code
fusion: product            # how BCF acts on the two Gaussians (bcf_trl.fusion.FUSION_RULES), in exploration and deployment:
                           #   product: tanh of the product of Gaussians (the paper's rule)
                           #   blend: s * prior action + (1 - s) * tanh(policy mean), s the product's prior share
policy_spread: mixture     # the policy's std in the product: mixture (the members' own std and their disagreement)
                           # or disagreement (the std of the members' means alone)
share_reduce: none         # none: a prior share per action dimension (the paper's); max | mean | pooled | task: one share
                           # for the whole action, the dimensions' largest, mean, sum(var_pol) / sum(var_pol + var_prior), or that weighted by how
                           # far each dimension moves the task (the reacher's flange: J_p's column norms)
ood_gate: null             # null: no floor; [low, high]: the prior's share is at least the linear gate of the largest
                           # dimension's action disagreement between low and high (deployment.ood_gate calibrates them)
deployment:                # how a trained BCF deploys (the deploy file, eval.json); exploration keeps the keys above.
  fusion: null             #   null: the training's fusion; product | blend
  share_reduce: null       #   null: the training's share_reduce; none | max | mean | pooled | task
  ood_gate: null           #   null: no floor; [q_low, q_high]: after training, BCF's rollouts of calibration_episodes
                           #   episodes of the training distribution give the largest dimension's action disagreement's
                           #   two quantiles, and the prior's share is at least the linear gate between them (ood_gate)
  novelty_gate: null       #   null: none; [q_low, q_high]: the observations of the same rollouts become a novelty detector
                           #   (bcf_trl.modules.novelty), its gate between those quantiles of their leave-one-episode-out
                           #   nearest-neighbour distances: familiar states share by the action disagreement, novel by the above
  calibration_episodes: 20
  calibration_seed: 1000   # apart from every evaluation seed
share_gate: null           # null: the product's share; [low, high]: the prior's share rises linearly from 0 at the
                           # policy's action-units spread `low` to 1 at `high` (policy_spread action_*; recipes/calibrate_gate.py)

network:
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  prior_fn_scale: null     # randomized prior functions: scale of a fixed random net per member
  critic_layer_norm: false # LayerNorm in every hidden layer of the critics (bounds Q's extrapolation;
                           # the reacher's critics diverge without it, docs/RESULTS.md)

optim:
  batch_size: 100          # per member: each update draws [members, batch_size]
  utd: 1.0                 # gradient updates per collected frame (each member, its own batch), as the paper's code
  lr: 1.0e-3               # env=panda: 3e-4 (optim_env/panda.yaml)
  gamma: 0.99
  polyak: 0.995
  alpha_init: 1.0
  fixed_alpha: false        # true: the entropy temperature stays at alpha_init (not tuned toward target_entropy)
  target_entropy: -7.0     # of each member's tanh-Gaussian; null: -|A| (SAC's heuristic). -7 is the original code's
                           # value on nav (members certain enough to take over from the prior) and -|A| on panda
  bc_weight: ${algo.bc_weight} # behaviour term of each member's actor toward the executed action (TD3+BC's form);
                           # algo/bcf.yaml: 0.4 (docs/RESULTS.md, "Making BCF learn"); the baselines: 0, their published form
  bc_schedule: []          # [[frames, weight], ...]: the term's weight steps to `weight` once more than `frames` are
                           # collected (the reacher's best measured: [[50000, 0.1], [80000, 0.0]], docs/RESULTS.md)
  n_steps: 10              # n-step TD targets (1: SAC's one-step target); cut at episode ends and batch ends
  warmup_frames: 1000      # frames collected before the first update
  random_frames: ${algo.random_frames}  # frames of uniform random actions first (sac: 1000, the others: 0)
  loss_function: l2
  precision: fp32          # bf16: the networks' matrix products in bfloat16 during updates (fp32 master
                           # weights, losses and targets); needs AMX-BF16 / AVX512-BF16, else fp32 with a warning
  loop_critics: false      # true: the twin critics one after the other instead of by vmap (same numbers to
                           # float32 rounding; one agent's update 1.2x faster here, an ensemble's unchanged: RESULTS)
  compile: false           # torch.compile the loss forward+backward (fp32: same numbers; slower here, see RESULTS)
  cudagraphs: false        # device=cuda only: the whole update recorded once as a CUDA graph and replayed
                           # (tensordict's CudaGraphModule, as TorchRL's SAC recipe); not with optim.bc_schedule

buffer:
  size: 1000000
  memmap: false            # LazyMemmapStorage in the run folder instead of RAM
  device: null             # the rows' device: null = the run's device (a 1e6 buffer of nav is about 0.3 GB);
                           # cpu keeps them in RAM and copies each sampled batch to the GPU from pinned memory

collector:
  total_frames: 9000       # the README's short run (9 minutes of CPU at UTD 1); results use 40000 (docs/RESULTS.md)
  frames_per_batch: 100
  env_batch: 1             # worlds stepped per collector call
  workers: 1               # > 1: MultiSyncCollector

eval:
  every_frames: 3000
  episodes: 10             # one batched world per episode
  seed: 12345              # the same evaluation episodes at every evaluation and for every mode
  modes: ${algo.eval_modes}  # bcf: [policy, bcf, prior]; the baselines: [policy, prior]
  critic_diagnostics: true # log Q against Monte-Carlo returns on the evaluation episodes (bcf_trl.trainers.diagnostics)

checkpoint_every: 3000     # frames; also written at exit and on SIGINT / SIGTERM
snapshot_at_frames: []     # frames at which the policy's deploy file is also kept, as <run dir>/snapshots/frames_<n>.pt
                           # (the weights after the first batch reaching n; for figures of the policy over training)

logger:
  backend: csv             # csv | tensorboard | wandb | none (metrics.csv is always written)
  every_frames: 500
  experiment: null

hydra:
  run:
    dir: runs/${env.name}/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    # <label>/seed<k>, the label the algorithm and the job's overrides (bcf, bcf,sigma_d=0.5, ...) less the
    # excluded keys below and those the sweep holds constant (recipes/bcf_sac.py adds them): every job of a
    # sweep its own folder (bcf_sac.py refuses a sweep whose jobs would share one), and the layout that
    # recipes/plot_compare.py aggregates
    subdir: ${run_label:${algo.name},${hydra.job.override_dirname}}/seed${seed}
  job:
    chdir: false
    config:
      override_dirname:
        # Not in the folder name: the seed (seed<k>) and the algorithm (the label's head) are already,
        # and the rest does not change what a run computes
        exclude_keys: [seed, algo, resume, skip_finished, progress, plot, threads, logger.backend, logger.experiment]
