"""The control prior alone: evaluation only, nothing is trained.

Its agent is BCF's, untrained; only its ``prior`` deploy mode (the
controller's own action on the noiseless sensors) is evaluated.
"""

from __future__ import annotations

from bcf_trl.algorithms._base import Algorithm
from bcf_trl.algorithms.bcf import build

ALGORITHM = Algorithm(name="prior", build=build, modes=("prior",), trainable=False, deployed="prior")
