# The control prior alone (evaluation only: nothing is trained).
name: prior
