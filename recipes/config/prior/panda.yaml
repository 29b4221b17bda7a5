# Default prior of env=panda.
defaults:
  - rrmc
