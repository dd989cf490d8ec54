"""Built-in arm models with their joint limits (radians), as Corke's toolboxes tabulate them.

* ``puma560``: Corke's standard-DH PUMA 560 without the pedestal (d1 = 0: the base frame sits on
  the shoulder axis), the limits of ``roboticstoolbox.models.DH.Puma560``.
* ``ur5``: Universal Robots UR5, standard DH (``roboticstoolbox.models.DH.UR5``); every joint
  ±2π (the controller's range; the toolbox gives none).
* ``panda``: Franka Emika Panda, 7 joints, modified DH with the flange and the hand's tool
  transform (``roboticstoolbox.models.DH.Panda``) and Franka's limits.

A test checks fkine and jacob0 of each against the toolbox at random q (the ``robots`` extra).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from vsgen.runtime.model.kinematics import DH, PUMA560

__all__ = ["ARMS", "arm"]

_PI = np.pi
_PANDA_TOOL = np.array([[np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0],
                        [-np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0],
                        [0.0, 0.0, 1.0, 0.103],
                        [0.0, 0.0, 0.0, 1.0]])

ARMS: dict[str, DH] = {
    "puma560": dataclasses.replace(PUMA560, qlim=np.radians(
        [[-160.0, -45.0, -225.0, -110.0, -100.0, -266.0],
         [160.0, 225.0, 45.0, 170.0, 100.0, 266.0]])),
    "ur5": DH(a=[0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
              d=[0.089459, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
              alpha=[_PI / 2, 0.0, 0.0, _PI / 2, -_PI / 2, 0.0],
              qlim=np.array([[-2 * _PI] * 6, [2 * _PI] * 6])),
    "panda": DH(a=[0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088],
                d=[0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.107],
                alpha=[0.0, -_PI / 2, _PI / 2, _PI / 2, -_PI / 2, _PI / 2, _PI / 2],
                modified=True, tool=_PANDA_TOOL,
                qlim=np.array([[-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
                               [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]])),
}


def arm(name: str) -> DH:
    """The built-in model ``name`` (a key of :data:`ARMS`)."""
    try:
        return ARMS[name]
    except KeyError:
        raise KeyError(f"unknown arm {name!r}; built-in: {', '.join(ARMS)}") from None
