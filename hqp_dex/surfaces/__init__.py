"""Object surfaces as symbolic charts (section 2.2): planar closed curves and spatial surfaces,
with their Gauss frames, normals, the matrix ``C`` of eq. (7) and closest-point projection."""

from hqp_dex.surfaces.closest_point import ClosestPoint, closest_point
from hqp_dex.surfaces.curves import Ellipse, FourierStarCurve
from hqp_dex.surfaces.solids import Ellipsoid, Sphere, Superquadric, UnevenSuperquadric
from hqp_dex.surfaces.surface import Surface, SurfaceGeometry

__all__ = [
    "ClosestPoint",
    "Ellipse",
    "Ellipsoid",
    "FourierStarCurve",
    "Sphere",
    "Superquadric",
    "Surface",
    "SurfaceGeometry",
    "UnevenSuperquadric",
    "closest_point",
]
