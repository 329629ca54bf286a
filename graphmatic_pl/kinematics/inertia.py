"""A robot's masses (a URDF's ``<inertial>`` elements), kept per body so that ``to-urdf`` writes them back.

A :class:`BodyInertia` is the mass of one body of the chain (0 the base, i the link joint i moves: the bodies of
:mod:`graphmatic_pl.kinematics.shapes`), its centre of mass and its inertia about that centre, both in the body's
D-H frame. A body made of several URDF links (a wrist and its flange, ``tool0``, a gripper mount) holds their sum:
the masses added, the centre of mass their mean weighted by mass, and the inertias turned into the body's frame and
moved to that centre by the parallel-axis theorem, ``I = sum_k R_k I_k R_k^T + m_k (|d_k|^2 1 - d_k d_k^T)`` with
``d_k`` link k's centre of mass from the body's.

Masses describe the robot and change no sample: they stay out of the family's digest. Nothing in the package uses
them but the export (a dynamics simulator or MoveIt's planners read them from the URDF).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["BodyInertia", "combine", "inertia_matrix", "inertia_entries"]


def inertia_matrix(entries: Sequence[float]) -> np.ndarray:
    """The symmetric 3x3 inertia of URDF's six entries ``ixx, ixy, ixz, iyy, iyz, izz``."""
    ixx, ixy, ixz, iyy, iyz, izz = (float(v) for v in entries)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def inertia_entries(matrix: np.ndarray) -> tuple[float, ...]:
    """URDF's six entries ``ixx, ixy, ixz, iyy, iyz, izz`` of a 3x3 inertia (its symmetric part)."""
    m = (np.asarray(matrix, dtype=np.float64) + np.asarray(matrix, dtype=np.float64).T) / 2
    return tuple(float(v) for v in (m[0, 0], m[0, 1], m[0, 2], m[1, 1], m[1, 2], m[2, 2]))


@dataclass(frozen=True)
class BodyInertia:
    """The mass of one body, in its D-H frame (metres, kilograms).

    Attributes:
        body: 0 for the base, i for the link joint i moves.
        mass: kilograms, > 0.
        com: the centre of mass in the body's D-H frame.
        inertia: ``ixx, ixy, ixz, iyy, iyz, izz`` about the centre of mass, along the D-H frame's axes, kg m^2.
    """

    body: int
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]

    def moved(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(com, inertia)`` seen in another frame: ``pose`` (4x4) takes the body's D-H frame to it (a URDF link's
        frame <- the D-H frame); the inertia turned by its rotation, ``R I R^T``."""
        pose = np.asarray(pose, dtype=np.float64)
        rot = pose[:3, :3]
        return rot @ np.asarray(self.com) + pose[:3, 3], rot @ inertia_matrix(self.inertia) @ rot.T


def combine(body: int, parts: Sequence[tuple[float, np.ndarray, np.ndarray]]) -> BodyInertia:
    """One body's inertia from its links' ``(mass, com, inertia)``, each in the body's frame (``com`` (3,),
    ``inertia`` (3, 3) about that link's centre of mass, along the body frame's axes)."""
    mass = float(sum(m for m, _, _ in parts))
    com = sum(m * np.asarray(c, dtype=np.float64) for m, c, _ in parts) / mass
    total = np.zeros((3, 3))
    for m, c, inertia in parts:
        d = np.asarray(c, dtype=np.float64) - com
        total += np.asarray(inertia, dtype=np.float64) + m * ((d @ d) * np.eye(3) - np.outer(d, d))
    return BodyInertia(body=body, mass=mass, com=tuple(float(v) for v in com), inertia=inertia_entries(total))
