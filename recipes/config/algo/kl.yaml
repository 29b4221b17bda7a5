# SAC with beta * KL(prior || policy) in place of the entropy term, in the actor
# loss and the soft target (the original BCF code's use_kl;
# src/bcf_trl/algorithms/kl.py).
name: kl
members: 1
bc_weight: 0.0               # optim.bc_weight: the published algorithm has none; set algo.bc_weight to add it
random_frames: 0
eval_modes: [policy, prior]  # policy: the actor's mean
target_kl: 1.0e-2            # nats, summed over actions; original code: 1e-2
beta_init: 1.0               # as optim.alpha_init
