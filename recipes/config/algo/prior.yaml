# The control prior alone (evaluation only: nothing is trained).
name: prior
members: 10                  # unused: the untrained agent around the prior is BCF's
bc_weight: 0.0               # unused
random_frames: 0
eval_modes: [prior]
