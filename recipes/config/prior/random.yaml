# Uniform random actions (bcf_trl.priors.navigation.RandomController); reads no noisy sensor.
name: random
sigma_d: 0.5
sigma_model: 0.0
options:
  seed: null
