"""Decomposition of a course over the 13 cell joints: task trajectory, rule-based split, optimal NLP."""

from .multires import optimal
from .nlp import NlpOptions, build_nlp
from .result import Decomposition, InfeasiblePlanError, TaskTrajectory, WaypointIssue
from .rule_based import Thresholds, rule_based
from .task import task_from_frames, task_trajectory

__all__ = ["task_trajectory", "task_from_frames", "rule_based", "optimal", "build_nlp", "NlpOptions",
           "Decomposition", "TaskTrajectory", "WaypointIssue", "InfeasiblePlanError", "Thresholds"]
