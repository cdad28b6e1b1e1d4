"""Fiber paths on mandrels (thesis section 6.4.1): courses, reference curves, plies.

All in the mandrel frame [m]; angles [rad]. See :class:`Course` for the frames the decomposition uses.
"""

from .constant_angle import DEFAULT_MAX_LENGTH, as_reference, constant_angle, helix_angle
from .course import Course, discrete_curvatures, point_curvature
from .curvature_limited import MIN_STEERING_RADIUS, OPTIONS, curvature_limited, golden_section
from .geodesic import ShootResult, geodesic, shoot
from .plane_intersection import plane_intersection, reference_plane
from .plies import (
                    DEFAULT_ROUTES,
                    TOW_WIDTH,
                    Ply,
                    constant_angle_ply,
                    course_width,
                    cut_course,
                    extend_to_boundary,
                    offset_course,
                    offset_ply,
                    y_shape_ply,
)

__all__ = [
                    "DEFAULT_MAX_LENGTH",
                    "DEFAULT_ROUTES",
                    "MIN_STEERING_RADIUS",
                    "OPTIONS",
                    "TOW_WIDTH",
                    "Course",
                    "Ply",
                    "ShootResult",
                    "as_reference",
                    "constant_angle",
                    "constant_angle_ply",
                    "course_width",
                    "curvature_limited",
                    "cut_course",
                    "discrete_curvatures",
                    "extend_to_boundary",
                    "geodesic",
                    "golden_section",
                    "helix_angle",
                    "offset_course",
                    "offset_ply",
                    "plane_intersection",
                    "point_curvature",
                    "reference_plane",
                    "shoot",
                    "y_shape_ply",
]
