"""Grad-CAM heatmaps and the quantitative focus evaluation (heatmap vs the person's mask)."""

from walkintent.focus.evaluate import evaluate_focus
from walkintent.gradcam import GradCAM, normalize_cam

__all__ = ["GradCAM", "evaluate_focus", "normalize_cam"]
