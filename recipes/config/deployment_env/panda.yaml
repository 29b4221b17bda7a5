# @package deployment
# How BCF deploys on env=panda (exploration keeps config.yaml's fusion): the blend (each expert's own action,
# weighed by the prior's share, so a confident wrong policy pulls by at most 1 - share), one prior share for the
# whole arm from the two experts' pooled variances, and a floor that hands the prior the arm wherever the members
# disagree about the executed action more than on 90-99% of the training distribution's states. Behind the robot
# the per-joint product reaches 0.03 of the goals on the 50k files (65% end at a joint limit) and 0.29 on the 110k
# ones; this deployment 1.00 and 0.95, every front goal kept (docs/studies/confidence.md, "One share and an
# out-of-distribution floor").
fusion: blend
share_reduce: pooled
ood_gate: [0.9, 0.99]
