"""Scenes: the object a map lights (a mesh from a file, or domega's unit sphere), a camera, and an
optional ground plane; ray casting against them (Embree). See :mod:`.mesh`, :mod:`.camera`,
:mod:`.trace`.

The unit sphere at the origin with no ground is :data:`SPHERE`, the default scene: its default
cameras are the framings domega has always used (:mod:`domega.shading.points`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .camera import CAMERAS, Camera, frame_sphere, parse_vector
from .mesh import Mesh, load_mesh, mesh_from_arrays
from .trace import GROUND, OBJECT, Ground, Hits, Tracer


@dataclass(frozen=True, eq=False)
class Scene:
    """What is rendered: ``mesh`` (None: the unit sphere), ``camera`` (None: the default framing),
    ``ground`` (None: none; True: under the object's lowest point; or a :class:`Ground`)."""

    mesh: Mesh | None = None
    camera: Camera | None = None
    ground: Ground | bool | None = None

    @property
    def is_sphere(self) -> bool:
        return self.mesh is None

    @property
    def plane(self) -> Ground | None:
        """The ground plane, placed: under the mesh's lowest vertex, or at y = -1 under the sphere."""
        if self.ground is None or self.ground is False:
            return None
        if isinstance(self.ground, Ground):
            return self.ground
        return Ground(-1.0 if self.mesh is None else float(self.mesh.vertices[:, 1].min()))

    @property
    def occludes(self) -> bool:
        """Whether anything can shadow a point: a mesh, or the sphere with a ground."""
        return self.mesh is not None or self.plane is not None

    def tracer(self) -> Tracer:
        return Tracer(self.mesh, self.plane)


#: the default scene: domega's unit sphere, nothing else
SPHERE = Scene()

__all__ = ["CAMERAS", "Camera", "GROUND", "Ground", "Hits", "Mesh", "OBJECT", "SPHERE", "Scene", "Tracer",
           "frame_sphere", "load_mesh", "mesh_from_arrays", "parse_vector"]
