"""Shading points (n, w_o): cameras on a sphere, or arrays from NumPy or a G-buffer."""

from .points import CAMERAS, ShadingPoints, orthographic_sphere, perspective_sphere, shading_points

__all__ = ["CAMERAS", "ShadingPoints", "orthographic_sphere", "perspective_sphere", "shading_points"]
