"""Decomposition of a course over the 13 cell joints: task trajectory, rule-based split, optimal NLP.

Modules: :mod:`.task` (task trajectories), :mod:`.rule_based` (the thesis's split), :mod:`.nlp` (the problem:
declared constraint blocks, the per-waypoint model, the NLP on a set of waypoints), :mod:`.nodes` (the node
strategy: grid nodes, filling in between, refinement, fallback; :func:`optimal`), :mod:`.global_start`,
:mod:`.result` and :mod:`.stats` (value objects). The safe set itself (:class:`ThresholdOptions`,
:class:`IssueKind`, :func:`constraints.safe_set.joint_issues`) lives in :mod:`constraints.safe_set`.
"""

from constraints.safe_set import IssueKind, ThresholdOptions, WaypointIssue

from .nlp import NlpOptions, WaypointModel, build_nlp
from .nodes import optimal
from .result import Decomposition, InfeasiblePlanError, TaskTrajectory
from .rule_based import rule_based
from .stats import RuleStats, SolveStats
from .task import task_from_frames, task_trajectory

__all__ = [
           "Decomposition",
           "InfeasiblePlanError",
           "IssueKind",
           "NlpOptions",
           "RuleStats",
           "SolveStats",
           "TaskTrajectory",
           "ThresholdOptions",
           "WaypointIssue",
           "WaypointModel",
           "build_nlp",
           "optimal",
           "rule_based",
           "task_from_frames",
           "task_trajectory",
]
