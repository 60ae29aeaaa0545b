"""Shading points (n, w_o): cameras on a sphere or a scene, or arrays from NumPy or a G-buffer."""

from .points import CAMERAS, ShadingPoints, orthographic_sphere, perspective_sphere, shading_points

__all__ = ["CAMERAS", "ShadingPoints", "orthographic_sphere", "perspective_sphere", "scene_points",
           "shading_points"]


def __getattr__(name):
    if name == "scene_points":  # loads the scene package (trimesh, Embree) on first use only
        from .scene import scene_points

        return scene_points
    raise AttributeError(name)
