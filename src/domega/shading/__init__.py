"""Shading points (n, w_o): cameras on a sphere, or arrays from NumPy or a G-buffer."""

from .points import ShadingPoints, orthographic_sphere, perspective_sphere

__all__ = ["ShadingPoints", "orthographic_sphere", "perspective_sphere"]
