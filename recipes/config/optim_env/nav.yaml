# @package optim
# Learning settings of env=nav that differ from config.yaml's shared ones: none
# (config.yaml's optim block was tuned on navigation, docs/RESULTS.md "Making BCF learn").
