"""The Franka Emika Panda's published kinematic parameters.

Craig's modified Denavit-Hartenberg convention: frame i is reached from frame
i-1 by Rot_x(alpha_i) Trans_x(a_i) Rot_z(q_i) Trans_z(d_i). Lengths in metres,
angles in radians, velocities in rad/s (Franka Control Interface documentation,
"Robot and interface specifications").
"""

from __future__ import annotations

import math

NUM_JOINTS = 7

DH_A: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
DH_D: tuple[float, ...] = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
DH_ALPHA: tuple[float, ...] = (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2)
FLANGE_D = 0.107  # flange offset along the last joint's z axis

Q_MIN: tuple[float, ...] = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
Q_MAX: tuple[float, ...] = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
QDOT_MAX: tuple[float, ...] = (2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100)

# Franka's "ready" pose: elbow up, flange pointing down; a sensible neutral posture.
Q_READY: tuple[float, ...] = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)

__all__ = ["DH_A", "DH_ALPHA", "DH_D", "FLANGE_D", "NUM_JOINTS", "QDOT_MAX", "Q_MAX", "Q_MIN", "Q_READY"]
