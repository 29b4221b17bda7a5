# Multiplicative Controller Fusion (Rana et al. 2020): one SAC agent's Gaussian
# fused with the prior's by the weighted product, weights alpha (prior) and
# 1 - alpha (policy) (src/bcf_trl/algorithms/mcf.py).
name: mcf
members: 1
bc_weight: 0.0               # optim.bc_weight: the published algorithm has none; set algo.bc_weight to add it
random_frames: 0
eval_modes: [policy, prior]  # policy: the fused Gaussian's mean at the current (final) alpha
schedule: exponential        # exponential: alpha = floor ** (frames / decay_frames); or inverse_sigmoid
alpha_floor: 0.05            # alpha from decay_frames on (our choice: the prior keeps a 5% say)
decay_frames: ${collector.total_frames}  # alpha reaches the floor at the end of training
steepness: 10.0              # inverse_sigmoid only: slope of the logistic step at mid-decay
