"""Inverse kinematics with a trained model: the learned seed and its batched refinement.

* :func:`solve` / :class:`LearnedIK`: the model's angles for target poses on any arm of its family, refined by
  :func:`refine` until the tolerances hold (``python -m graphmatic_pl solve`` on Parquet files).
* :func:`refine`: batched damped least squares from any start (:class:`JointLimits`, :class:`IKSolution`), compiled
  (numba) on the CPU, torch elsewhere; :class:`Refiner`: the same for one arm prepared once, NumPy in and out, the
  path for one target at a time.
* :mod:`graphmatic_pl.ik.analytic`: every exact solution by EAIK on the arms it decomposes (``solve(...,
  method="analytic" | "auto")``).
"""

from graphmatic_pl.ik.refine import IKSolution, JointLimits, Refiner, RefineResult, refine
from graphmatic_pl.ik.solver import LearnedIK, solve, target_frames

__all__ = ["IKSolution", "JointLimits", "LearnedIK", "RefineResult", "Refiner", "refine", "solve", "target_frames"]
