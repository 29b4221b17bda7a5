# CORE-RL (Cheng et al. 2019): a = pi(s) / (1 + lambda) + lambda / (1 + lambda) * prior(s),
# lambda = lambda_max * (1 - exp(-steepness * |TD error|)) from the first critic
# on the last transition (src/bcf_trl/algorithms/corerl.py).
name: corerl
members: 1
bc_weight: 0.0               # optim.bc_weight: the published algorithm has none; set algo.bc_weight to add it
random_frames: 0
eval_modes: [policy, prior]  # policy: the actor alone (lambda needs the reward; see corerl.py)
lambda_max: 15.0             # original: 15
steepness: 0.3               # C; original: 0.3
