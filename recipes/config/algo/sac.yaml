# Soft actor-critic: one agent, no prior (src/bcf_trl/algorithms/sac.py).
name: sac
members: 1                   # one SAC agent
# Uniform random actions first, as SpinningUp's start_steps and the original
# BCF code's SAC baseline do; 1000 here (SpinningUp: 10000) so that a run of
# the default 12000-frame budget spends under a tenth of it acting blindly,
# and equal to optim.warmup_frames: the first update sees only uniform data.
bc_weight: 0.0               # optim.bc_weight: the published algorithm has none; set algo.bc_weight to add it
random_frames: 1000
eval_modes: [policy, prior]  # policy: the actor's mean
