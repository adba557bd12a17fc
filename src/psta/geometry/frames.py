"""Frame conversions for users whose data is NED / FRD (PX4, ArduPilot, ROS aerospace).

psta's frames: world **ENU** (x east, y north, z up) and body **FLU** (x
forward, y left, z up); rotations map body to world.  Other frames, all
right-handed: world NED (x north, y east, z down), body FRD (x forward, y
right, z down).

.. math::

    p_{ENU} = T\\, p_{NED},\\ T = \\begin{bmatrix} 0&1&0\\\\1&0&0\\\\0&0&-1 \\end{bmatrix};
    \\quad v_{FLU} = S\\, v_{FRD},\\ S = \\mathrm{diag}(1, -1, -1);
    \\quad R_{ENU \\leftarrow FLU} = T\\, R_{NED \\leftarrow FRD}\\, S

(``T`` and ``S`` are their own inverses, so the same functions convert back).
Plain NumPy, any leading batch axes.
"""

from __future__ import annotations

import numpy as np

NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


def ned_to_enu(v) -> np.ndarray:
    """A world vector (position, velocity, acceleration, force) from NED to ENU; and back."""
    return np.asarray(v, float) @ NED_TO_ENU.T


enu_to_ned = ned_to_enu


def frd_to_flu(v) -> np.ndarray:
    """A body vector (angular velocity, moment) from FRD to FLU; and back."""
    return np.asarray(v, float) @ FRD_TO_FLU.T


flu_to_frd = frd_to_flu


def rotation_ned_frd_to_enu_flu(R) -> np.ndarray:
    """``R_{ENU<-FLU}`` of an attitude given as ``R_{NED<-FRD}``; and back."""
    return NED_TO_ENU @ np.asarray(R, float) @ FRD_TO_FLU


rotation_enu_flu_to_ned_frd = rotation_ned_frd_to_enu_flu


def yaw_ned_to_enu(psi) -> np.ndarray:
    """Heading: NED yaw (from north, clockwise) to ENU yaw (from east, counter-clockwise)."""
    return np.pi / 2.0 - np.asarray(psi, float)


yaw_enu_to_ned = yaw_ned_to_enu
