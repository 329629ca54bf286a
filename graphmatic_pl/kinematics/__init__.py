"""Kinematics: manipulator families (D-H tables with ranges), D-H chains and end-effector poses."""

from graphmatic_pl.kinematics.dh import chain_frames, dh_chain, dh_frames, dh_matrices
from graphmatic_pl.kinematics.family import DH_FIELDS, DHTable, Family, JointSpec, bundled_families, load_family
from graphmatic_pl.kinematics.pose import matrix_to_quat, matrix_to_rpy, pose_from_matrix, rpy_to_matrix

__all__ = [
    "DH_FIELDS",
    "DHTable",
    "Family",
    "JointSpec",
    "bundled_families",
    "chain_frames",
    "dh_chain",
    "dh_frames",
    "dh_matrices",
    "load_family",
    "matrix_to_quat",
    "matrix_to_rpy",
    "pose_from_matrix",
    "rpy_to_matrix",
]
