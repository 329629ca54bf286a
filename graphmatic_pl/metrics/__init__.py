"""Metrics: pose errors between predicted and target end-effector poses, and their summaries."""

from graphmatic_pl.metrics.callback import PoseMetrics, pose_metrics
from graphmatic_pl.metrics.pose_errors import (
    angle_difference,
    euler_error_deg,
    geodesic_error_deg,
    geodesic_error_deg_from_matrix,
    position_error_cm,
    summarize,
)

__all__ = [
    "PoseMetrics",
    "pose_metrics",
    "angle_difference",
    "euler_error_deg",
    "geodesic_error_deg",
    "geodesic_error_deg_from_matrix",
    "position_error_cm",
    "summarize",
]
