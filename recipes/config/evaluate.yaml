# Deployment evaluation (DESIGN §4): the prior alone, the policy alone and BCF
# on the same seeded episodes.
#   python recipes/evaluate.py env=nav checkpoint=PATH episodes=20 seed=0 [env.arena_file=PATH] [plot=true]
#   python recipes/evaluate.py env=nav algo=prior episodes=50 seed=0 [prior=apf|p|random]
defaults:
  - config
  - _self_

checkpoint: null       # a checkpoint.pt of recipes/bcf_sac.py or a deploy file of recipes/export.py (not needed with algo=prior)
deploy_sigma_d: null   # the prior's std floor at deployment instead of the checkpoint's (smaller: trust the prior more)
deploy_fusion: null    # BCF's fusion rule at deployment instead of the checkpoint's (product | blend)
deploy_share_reduce: null # one prior share for the whole action at deployment (none | max | mean | pooled | task)
deploy_policy_spread: null # the policy's std in BCF's product at deployment instead of the checkpoint's (mixture | disagreement)
deploy_share_gate: null  # [low, high]: the prior's share gated on the policy's action-units spread at deployment
episodes: 20
seed: 0
plot: false            # write the paper-style figures into the run folder
video: false           # write video_<env>_<mode>.gif of one episode per mode into the run folder (panda: needs MUJOCO_GL)
video_episode: 0       # which evaluation episode the videos show
video_every: 1         # keep every k-th step (1: one frame per step)
video_fps: 20          # GIF frame rate (the tasks run at 10 Hz / 20 Hz)
video_dpi: 80          # nav frames are round([8, 4.5] * dpi) pixels
modes: null            # default: all three with a checkpoint, [prior] with algo=prior
progress: false

hydra:
  run:
    dir: runs/eval/${env.name}/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
