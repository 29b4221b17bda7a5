# @package optim
# Learning settings of env=panda that differ from config.yaml's shared ones.
# At lr 1e-3 the reacher's critics diverge (loss 71 -> 3870 in 20k frames, the members'
# Q spread 135) and the policy climbs their extrapolation into the joint limits;
# at 3e-4 they stay together (docs/RESULTS.md, "Panda reacher: making BCF learn").
lr: 3.0e-4
