"""Mandrels: parametric surfaces, the Y-shape and meshes behind one interface (:class:`Mandrel`).

All geometry in the mandrel frame [m]; surfaces of revolution have their axis along z from z = 0.
"""

from .base import (
                   FixedReference,
                   Mandrel,
                   PrincipalCurvatures,
                   ReferenceField,
                   SurfacePoint,
                   SurfaceSample,
                   mandrel_from_dict,
)
from .bowl import Bowl
from .cone import Cone
from .cylinder import Cylinder
from .mesh import MeshMandrel
from .plane import Plane
from .revolution import ProfileArc, ProfileLine, SurfaceOfRevolution
from .sphere import Sphere
from .torus import Torus
from .yshape import RouteReference, YShape

__all__ = [
                   "Bowl",
                   "Cone",
                   "Cylinder",
                   "FixedReference",
                   "Mandrel",
                   "MeshMandrel",
                   "Plane",
                   "PrincipalCurvatures",
                   "ProfileArc",
                   "ProfileLine",
                   "ReferenceField",
                   "RouteReference",
                   "Sphere",
                   "SurfaceOfRevolution",
                   "SurfacePoint",
                   "SurfaceSample",
                   "Torus",
                   "YShape",
                   "mandrel_from_dict",
]
