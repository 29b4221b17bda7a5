# dm_control's viewer on a training checkpoint (recipes/view.py); nothing is written to disk.
#   python recipes/view.py checkpoint=PATH [mode=bcf|policy|prior] [seed=0] [+env.arena_file=office]
checkpoint: null
mode: bcf
seed: 0
env: {}                # overrides of the checkpoint's env options

defaults:
  - _self_
  - override hydra/job_logging: stdout

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    chdir: false
