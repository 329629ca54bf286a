"""Inverse kinematics with a trained model: the learned seed and its batched refinement.

* :func:`solve` / :class:`LearnedIK`: the model's angles for target poses on any arm of its family, refined by
  :func:`refine` until the tolerances hold (``python -m graphmatic_pl solve`` on Parquet files).
* :func:`refine`: batched damped least squares from any start (:class:`JointLimits`, :class:`IKSolution`).
"""

from graphmatic_pl.ik.refine import IKSolution, JointLimits, refine
from graphmatic_pl.ik.solver import LearnedIK, solve, target_frames

__all__ = ["IKSolution", "JointLimits", "LearnedIK", "refine", "solve", "target_frames"]
