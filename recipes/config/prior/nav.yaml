# Default prior of env=nav.
defaults:
  - apf
