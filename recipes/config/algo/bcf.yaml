# Bayesian Controller Fusion: explore and deploy with the product of the
# ensemble's Gaussian and the control prior's Gaussian.
name: bcf
members: 10                  # M, ensemble size
bc_weight: 0.4               # optim.bc_weight: without it the members never take over from the prior (docs/RESULTS.md)
random_frames: 0             # the prior explores from the first step
eval_modes: [policy, bcf, prior]
