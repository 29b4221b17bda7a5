# Residual policy learning (Silver et al. 2018; Johannink et al. 2019):
# executed = clip(prior(s) + residual(s), -1, 1); the buffer stores the residual
# (src/bcf_trl/algorithms/residual.py).
name: residual
members: 1
bc_weight: 0.0               # optim.bc_weight: the published algorithm has none; set algo.bc_weight to add it
random_frames: 0
eval_modes: [policy, prior]  # policy: prior + mean residual
# The actor's last layer starts near zero (weights x 1e-3, loc bias 0), so the
# first episodes execute the prior; its pre-squash std starts at init_std
# (our choice: the stock SAC head starts at 1.0, which would bury the prior in
# noise of the full action range).
init_std: 0.3
