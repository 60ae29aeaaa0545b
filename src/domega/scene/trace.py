"""Ray casting against a scene: Embree (the ``embreex`` package) for meshes, closed forms for the
unit sphere and the ground plane.

* :meth:`Tracer.intersect`: primary rays -> :class:`Hits` (position, shading normal, geometric
  normal, w_o, distance, which surface). A mesh hit's position and shading normal are
  interpolated in float64 from Embree's barycentrics (u, v): p = (1 - u - v) p0 + u p1 + v p2.
* :meth:`Tracer.occluded`: shadow rays -> a boolean per ray. Callers start them at
  :meth:`Tracer.shadow_origins`: the point moved along its geometric normal by
  :attr:`Tracer.epsilon` (1e-4 of the scene's radius, far above float32 rounding at the mesh's
  coordinates and far below its features), so a ray leaving the surface does not hit its own face.

Embree works in float32 (its BVH and ray records); the scene is small enough that this is
~1e-7 of its size. Rays are cast in blocks of :data:`BLOCK`, so memory stays bounded.

The ground (:class:`Ground`) is the plane y = height with normal +Y, infinite: a ray from above
it going down (d_y < 0) always hits it. The unit sphere at the origin is the sphere scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DomegaError
from .mesh import Mesh

#: rays per call into Embree
BLOCK = 1 << 20
#: surface ids in :attr:`Hits.surface`
OBJECT, GROUND = 0, 1


@dataclass(frozen=True)
class Ground:
    """The infinite plane y = ``height``, facing +Y."""

    height: float


@dataclass(frozen=True, eq=False)
class Hits:
    """The rays that hit something: index of the ray, and the surface point it found."""

    ray: np.ndarray  # (N,) int64 index into the cast rays
    positions: np.ndarray  # (N, 3)
    normals: np.ndarray  # (N, 3) unit shading normal
    geometric_normals: np.ndarray  # (N, 3) unit face normal
    view: np.ndarray  # (N, 3) unit w_o = -d
    distance: np.ndarray  # (N,) along the ray
    surface: np.ndarray  # (N,) int8: OBJECT or GROUND


class Tracer:
    """Casts rays against ``mesh`` (None: the unit sphere at the origin) and an optional ground."""

    def __init__(self, mesh: Mesh | None, ground: Ground | None = None):
        self.mesh = mesh
        self.ground = ground
        if mesh is None:
            centre, radius = np.zeros(3), 1.0
        else:
            centre, radius = mesh.bounding_sphere()
        self.centre, self.radius = centre, max(radius, 1e-12)
        self.epsilon = 1e-4 * self.radius
        self._embree = None
        if mesh is not None:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            self._embree = rtcore_scene.EmbreeScene()
            tri = np.ascontiguousarray(mesh.vertices[mesh.faces], dtype=np.float32)
            TriangleMesh(self._embree, tri)
        self.rays_cast = 0  # shadow and primary rays, for the benchmarks

    # ---- primary rays ----------------------------------------------------------------------

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """The nearest hit of every ray, on the object or the ground (rays that miss are left out)."""
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        n = len(o)
        self.rays_cast += n
        t_obj = np.full(n, np.inf)
        prim = np.full(n, -1, dtype=np.int64)
        u = np.zeros(n)
        v = np.zeros(n)
        if self.mesh is None:
            t_obj = _sphere_hit(o, d)
        else:
            for sl in _blocks(n):
                r = self._embree.run(np.ascontiguousarray(o[sl], dtype=np.float32),
                                     np.ascontiguousarray(d[sl], dtype=np.float32), output=1)
                hit = r["geomID"] != -1
                idx = np.flatnonzero(hit) + sl.start
                t_obj[idx] = r["tfar"][hit]
                prim[idx] = r["primID"][hit]
                u[idx], v[idx] = r["u"][hit], r["v"][hit]
        t_gnd = np.full(n, np.inf)
        if self.ground is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = (self.ground.height - o[:, 1]) / d[:, 1]
            t_gnd = np.where(np.isfinite(tg) & (tg > 0.0), tg, np.inf)
        on_obj = np.isfinite(t_obj) & (t_obj <= t_gnd)
        on_gnd = np.isfinite(t_gnd) & ~on_obj
        ray = np.flatnonzero(on_obj | on_gnd)
        surface = np.where(on_obj[ray], OBJECT, GROUND).astype(np.int8)
        t = np.where(on_obj[ray], t_obj[ray], t_gnd[ray])
        pos = o[ray] + t[:, None] * d[ray]
        sn = np.zeros((len(ray), 3))
        gn = np.zeros((len(ray), 3))
        g = surface == GROUND
        sn[g] = gn[g] = [0.0, 1.0, 0.0]
        if self.ground is not None:
            pos[g, 1] = self.ground.height
        ob = np.flatnonzero(~g)
        if self.mesh is None:
            p = pos[ob] / np.linalg.norm(pos[ob], axis=1, keepdims=True)
            pos[ob] = p
            sn[ob] = gn[ob] = p
        else:
            r = ray[ob]
            f = self.mesh.faces[prim[r]]
            b0, b1, b2 = 1.0 - u[r] - v[r], u[r], v[r]
            vx = self.mesh.vertices
            pos[ob] = b0[:, None] * vx[f[:, 0]] + b1[:, None] * vx[f[:, 1]] + b2[:, None] * vx[f[:, 2]]
            vn = self.mesh.vertex_normals
            s = b0[:, None] * vn[f[:, 0]] + b1[:, None] * vn[f[:, 1]] + b2[:, None] * vn[f[:, 2]]
            length = np.linalg.norm(s, axis=1, keepdims=True)
            gf = self.mesh.face_normals[prim[r]]
            sn[ob] = np.where(length > 1e-12, s / np.maximum(length, 1e-300), gf)
            gn[ob] = gf
        return Hits(ray, pos, sn, gn, -d[ray], t, surface)

    # ---- shadow rays -----------------------------------------------------------------------

    def shadow_origins(self, positions: np.ndarray, geometric_normals: np.ndarray) -> np.ndarray:
        """Shadow ray origins: each point moved off its surface along its geometric normal."""
        return positions + self.epsilon * geometric_normals

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Whether each ray (origin, unit direction) hits the object or the ground (bool, (N,))."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        n = len(o)
        self.rays_cast += n
        out = np.zeros(n, dtype=bool)
        if self.ground is not None:
            out |= (d[:, 1] < 0.0) & (o[:, 1] > self.ground.height)
        if self.mesh is None:
            out |= np.isfinite(_sphere_hit(o.astype(np.float64), d.astype(np.float64)))
            return out
        # Only rays that meet the mesh's bounding sphere can hit it (most of a ground point's rays miss it).
        todo = np.flatnonzero(~out & _meets_sphere(o, d, self.centre, self.radius * (1.0 + 1e-4) + self.epsilon))
        for sl in _blocks(len(todo)):
            idx = todo[sl]
            out[idx] = self._embree.run(o[idx], d[idx], query="OCCLUDED") != -1
        return out

    def contains(self, point) -> bool:
        """Whether ``point`` lies inside the closed object (odd number of crossings along 3 axes, by majority)."""
        p = np.asarray(point, dtype=np.float64)
        if self.mesh is None:
            return bool(p @ p < 1.0)
        dirs = np.array([[1.0, 0.3, 0.1], [-0.2, 1.0, 0.4], [0.1, -0.3, -1.0]])
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        votes = 0
        for d in dirs:
            count, o = 0, p.copy()
            for _ in range(10000):
                h = self._embree.run(o[None].astype(np.float32), d[None].astype(np.float32), output=1)
                if h["geomID"][0] == -1:
                    break
                count += 1
                o = o + (float(h["tfar"][0]) + self.epsilon) * d
            votes += count % 2
        return votes >= 2


def _blocks(n: int):
    for start in range(0, n, BLOCK):
        yield slice(start, min(n, start + BLOCK))


def _meets_sphere(o: np.ndarray, d: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Whether the ray o + t d (t >= 0, |d| = 1) comes within ``radius`` of ``centre``."""
    oc = o - centre.astype(o.dtype)
    b = np.einsum("nc,nc->n", oc, d)
    c = np.einsum("nc,nc->n", oc, oc) - radius * radius
    return (c <= 0.0) | ((b < 0.0) & (b * b - c >= 0.0))


def _sphere_hit(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance to the first hit of o + t d (t > 0) on the unit sphere at the origin, inf if none."""
    # |o + t d|^2 = 1: t^2 + 2 b t + c = 0, b = o.d, c = |o|^2 - 1.
    b = np.einsum("nc,nc->n", o, d)
    c = np.einsum("nc,nc->n", o, o) - 1.0
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    t0, t1 = -b - root, -b + root
    t = np.where(t0 > 1e-9, t0, t1)
    return np.where((disc > 0.0) & (t > 1e-9), t, np.inf)


def check_camera_outside(tracer: Tracer, eye) -> bool:
    """True if ``eye`` is inside the closed object (the caller warns)."""
    if tracer.mesh is None and tracer.ground is None:
        return False
    try:
        return tracer.contains(eye)
    except DomegaError:
        return False
