# Deployment evaluation (DESIGN §4): the prior alone, the policy alone and BCF
# on the same seeded episodes.
#   python recipes/evaluate.py env=nav checkpoint=PATH episodes=20 seed=0 [env.arena_file=PATH] [plot=true]
#   python recipes/evaluate.py env=nav algo=prior episodes=50 seed=0 [prior=apf|p|random]
defaults:
  - config
  - _self_

checkpoint: null       # a checkpoint.pt of recipes/bcf_sac.py (not needed with algo=prior)
episodes: 20
seed: 0
plot: false            # write the paper-style figures into the run folder
modes: null            # default: all three with a checkpoint, [prior] with algo=prior
progress: false

hydra:
  run:
    dir: runs/eval/${env.name}/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
