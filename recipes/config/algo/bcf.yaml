# Bayesian Controller Fusion: explore and deploy with the product of the
# ensemble's Gaussian and the control prior's Gaussian.
name: bcf
