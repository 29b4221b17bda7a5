# @package deployment
# How BCF deploys on env=nav: as it trains (config.yaml's deployment block). Neither one share nor the
# out-of-distribution floor helps here: the unseen arenas are not less certain than the training ones
# (docs/studies/confidence.md).
