"""coafp.constraints: limits, singularity measures, workspaces, AFP process limits and collision.

Every constraint is a signed margin (positive = safe) with its gradient over the 13 cell joints
(:class:`Margin`), plus a CasADi twin where the offline NLP needs one. ``collision`` (coal) and the
workspace figure (matplotlib) load on first use.
"""

from __future__ import annotations

from typing import Any

from .cell_margins import CellMargins, numba_available
from .limits import JointLimits, crank_angles_and_gradient
from .margin import Margin, stack_margins
from .platform_singularity import (
    PlatformSingularity,
    in_singularity_free_box,
    platform_singularity,
    tangency_margins,
    tangency_margins_sx,
)
from .process import (
    Alignment,
    ProcessLimits,
    alignment_margins,
    alignment_values,
    geodesic_curvature,
    layup_speed_margins,
    roller_alignment,
    steering_margins,
    steering_radius_for_tow,
)
from .singularity import (
    SerialSingularity,
    SingularityFactors,
    Trigger,
    elbow_margin,
    elbow_margin_sx,
    elbow_sx,
    elbow_trigger,
    factor_gradients,
    serial_singularity,
    shoulder_margin,
    shoulder_margin_sx,
    shoulder_sx,
    shoulder_trigger,
    singularity_constant,
    singularity_factors,
    singularity_margins,
    singularity_margins_sx,
    wrist_margin,
    wrist_margin_sx,
    wrist_trigger,
)
from .workspace import (
    PlatformWorkspace,
    PolarWorkspace,
    RadialBoundary,
    ReachabilityMap,
    constant_orientation_workspace,
    leg_discriminants,
    radial_boundary,
    reachability_map,
    tool_orientations,
    vertex_space_volume,
    workspace_figure,
)

_LAZY = {"CollisionBody", "CollisionModel", "PairDistance", "Clearance", "ClearanceReport"}

__all__ = [
    "Alignment",
    "CellMargins",
    "Clearance",
    "ClearanceReport",
    "CollisionBody",
    "CollisionModel",
    "JointLimits",
    "Margin",
    "PairDistance",
    "PlatformSingularity",
    "PlatformWorkspace",
    "PolarWorkspace",
    "ProcessLimits",
    "RadialBoundary",
    "ReachabilityMap",
    "SerialSingularity",
    "SingularityFactors",
    "Trigger",
    "alignment_margins",
    "alignment_values",
    "constant_orientation_workspace",
    "crank_angles_and_gradient",
    "elbow_margin",
    "elbow_margin_sx",
    "elbow_sx",
    "elbow_trigger",
    "factor_gradients",
    "geodesic_curvature",
    "in_singularity_free_box",
    "layup_speed_margins",
    "leg_discriminants",
    "numba_available",
    "platform_singularity",
    "radial_boundary",
    "reachability_map",
    "roller_alignment",
    "serial_singularity",
    "shoulder_margin",
    "shoulder_margin_sx",
    "shoulder_sx",
    "shoulder_trigger",
    "singularity_constant",
    "singularity_factors",
    "singularity_margins",
    "singularity_margins_sx",
    "stack_margins",
    "steering_margins",
    "steering_radius_for_tow",
    "tangency_margins",
    "tangency_margins_sx",
    "tool_orientations",
    "vertex_space_volume",
    "workspace_figure",
    "wrist_margin",
    "wrist_margin_sx",
    "wrist_trigger",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from . import collision

        value = globals()[name] = getattr(collision, name)     # loaded once; pdoc reads the module's dict
        return value
    raise AttributeError(f"module 'constraints' has no attribute {name!r}")
