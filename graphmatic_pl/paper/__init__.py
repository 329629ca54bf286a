"""The paper's reported numbers (Pandey et al., Tables I and II), shipped with the package.

``table1_learning.csv``: per Table I row (``DE-N-3-2-22`` ...), the training and test loss (MSE of the joint
angles, rad²) and R²; "test" is the extrapolation configuration. ``table2_pose_errors.csv``: per RG row,
mean and standard deviation of the position error (cm) and of the Euler orientation error (deg) on the
validation and the test (extrapolation) set. Copied verbatim from the paper's tables.
"""

from __future__ import annotations

import csv
from importlib import resources

__all__ = ["table1", "table2"]


def _read(name: str) -> dict[str, dict[str, float]]:
    text = (resources.files("graphmatic_pl.paper") / name).read_text()
    return {row.pop("name"): {k: float(v) for k, v in row.items()} for row in csv.DictReader(text.splitlines())}


def table1() -> dict[str, dict[str, float]]:
    """Table I by row name: ``train_loss``, ``train_r2``, ``test_loss``, ``test_r2``."""
    return _read("table1_learning.csv")


def table2() -> dict[str, dict[str, float]]:
    """Table II by row name: ``{val,test}_{pos_cm,orn_deg}_{mean,std}``."""
    return _read("table2_pose_errors.csv")
