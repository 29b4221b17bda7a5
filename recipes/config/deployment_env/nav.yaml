# @package deployment
# How BCF deploys on env=nav: as it trains (config.yaml's deployment block). Neither one share nor the
# out-of-distribution floor helps here: the unseen arenas are not less certain than the training ones
# (docs/studies/confidence.md). A detector of unfamiliar observations (novelty_gate: [0.9, 0.99]) hands the
# training arenas to the policy (SPL 0.817 against 0.803, no collision) but reaches three fewer unseen goals in 150
# (0.847 against 0.867), so the product stays ("A detector of unfamiliar observations").
