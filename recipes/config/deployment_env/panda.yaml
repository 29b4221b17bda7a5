# @package deployment
# How BCF deploys on env=panda (exploration keeps config.yaml's fusion): one prior share for the whole arm,
# the two experts' pooled variances, and a floor that hands the prior the arm wherever the members disagree
# about the executed action more than on 90-99% of the training distribution's states. Behind the robot the
# per-joint product reaches 0.03 of the goals (65% end at a joint limit); this deployment 1.00, with every
# front goal kept (docs/studies/confidence.md, "One share and an out-of-distribution floor").
share_reduce: pooled
ood_gate: [0.9, 0.99]
