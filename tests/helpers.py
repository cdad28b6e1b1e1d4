"""Test inputs more than one test file builds, from library calls only (no experiment module)."""

from __future__ import annotations

import numpy as np

from planner.decompose import NlpOptions, TaskTrajectory, task_from_frames
from planner.mandrels import Bowl

BOWL_COURSE_WIDTH = 8 * 3.175e-3
"""[m] 8 tows of 1/8" (assumption, as in ``experiments.bowl_radius``: the thesis's bowl course width is not
given)."""

BOWL_NLP_OPTIONS = NlpOptions(joint_margin=0.0, crank_margin=0.0, wrist_margin=np.deg2rad(3.6),
                              elbow_margin=0.005, shoulder_margin=0.01, min_tangency=0.01)
"""The NLP safe set of the bowl study (``experiments.bowl_radius.NLP_OPTIONS``; test_bowl_radius checks they
agree)."""


def bowl_hoop(bowl: Bowl, k: int = 0, width: float = BOWL_COURSE_WIDTH, n: int = 36) -> TaskTrajectory:
    """Shell hoop ``k`` of ``bowl`` (mandrel frame): the meridian point ``(k + 1/2) width`` of arc from the
    rim's edge, ``n`` points round the axis, roller frames x = hoop tangent, z = into the surface."""
    rs, zc = bowl.shell_radius, bowl.depth - bowl.shell_radius
    g = np.arctan2(-zc, bowl.radius) + (k + 0.5) * width / rs
    rho, zz = rs * np.cos(g), zc + rs * np.sin(g)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    sp = bowl.project(np.stack([rho * np.cos(t), rho * np.sin(t), np.full_like(t, zz)], 1))
    z = -sp.normals / np.linalg.norm(sp.normals, axis=1, keepdims=True)
    x = np.stack([-np.sin(t), np.cos(t), 0 * t], 1)
    x = x - np.sum(x * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, np.cross(z, x), z, sp.points, 1.0
    return task_from_frames(rho * t, T, f"hoop{k}")
