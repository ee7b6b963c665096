"""shadow: projective geometry, trajectories and linear-light visibility from two views.

Pure numpy (and torch where differentiable); no OpenCV and no file I/O. Each module
cites the section of Chuang & Kao 2006 or of docs/geometry.md it implements.
"""

from .failure import Failed
from .frame import ViewFrame
from .render import ViewResult, view_visibility
from .scene import Correspondences, GeometryError, Plane, SceneObject, lift_objects, solve_view

__all__ = [
    "Failed",
    "ViewFrame",
    "ViewResult",
    "view_visibility",
    "Correspondences",
    "GeometryError",
    "Plane",
    "SceneObject",
    "lift_objects",
    "solve_view",
]
