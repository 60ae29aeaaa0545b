"""Triangle meshes read from files (OBJ, PLY, glTF/GLB, via trimesh), checked for use as a scene.

The file's coordinates are world coordinates (+Y up, as everywhere in domega): nothing is
re-oriented, re-centred or re-scaled. Coincident vertices are merged (an OBJ written per face
corner would otherwise shade faceted), faces that lost an edge to the merge are dropped, and
vertex normals the file does not carry are computed from the faces, each face's unit normal
weighted by its interior angle at the vertex (Thuermer and Wuethrich 1998, "Computing vertex
normals from polygonal facets", J. Graphics Tools 3(1), doi:10.1080/10867651.1998.10487487).

A vertex whose normal sums to zero (faces cancelling, or only zero-area faces around it) gets
the normal of its first face of non-zero area, or +Y if it has none; such *degenerate normals*
are counted in :attr:`Mesh.degenerate_normals` (``domega render`` warns with the count).
Zero-area faces are counted too (:attr:`Mesh.degenerate_faces`); they are kept (Embree never
reports a hit on them).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DomegaError

#: file extensions read as meshes
MESH_SUFFIXES = (".obj", ".ply", ".gltf", ".glb", ".off", ".stl")


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in world coordinates, with unit vertex (shading) and face (geometric) normals."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    vertex_normals: np.ndarray  # (V, 3) unit
    face_normals: np.ndarray  # (F, 3) unit; zero rows for zero-area faces
    name: str = "mesh"
    degenerate_normals: int = 0  # vertices whose angle-weighted normal summed to zero
    degenerate_faces: int = 0  # faces of zero area
    normals_from_file: bool = False

    def __post_init__(self):
        for a in (self.vertices, self.faces, self.vertex_normals, self.face_normals):
            a.setflags(write=False)

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Centre (the bounding box's) and radius (to the farthest vertex) of a sphere holding the mesh."""
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        c = 0.5 * (lo + hi)
        return c, float(np.sqrt(((self.vertices - c) ** 2).sum(axis=1).max()))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)


def face_geometry(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (zero for zero-area faces) and the face areas."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    length = np.linalg.norm(cross, axis=1)
    good = length > 0.0
    n = np.zeros_like(cross)
    n[good] = cross[good] / length[good, None]
    return n, 0.5 * length


def angle_weighted_normals(vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray
                           ) -> tuple[np.ndarray, int]:
    """Vertex normals: sum of incident unit face normals times the face's angle at the vertex.

    Returns the unit normals and the count of degenerate vertices (module docstring).
    """
    nv = len(vertices)
    acc = np.zeros((nv, 3))
    for i in range(3):
        # The interior angle at corner i of every face, from the two edges leaving it.
        p = vertices[faces[:, i]]
        e1 = vertices[faces[:, (i + 1) % 3]] - p
        e2 = vertices[faces[:, (i + 2) % 3]] - p
        l1, l2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
        cos = np.einsum("fc,fc->f", e1, e2) / np.maximum(l1 * l2, 1e-300)
        angle = np.where((l1 > 0) & (l2 > 0), np.arccos(np.clip(cos, -1.0, 1.0)), 0.0)
        np.add.at(acc, faces[:, i], face_normals * angle[:, None])
    length = np.linalg.norm(acc, axis=1)
    used = np.zeros(nv, dtype=bool)
    used[faces.ravel()] = True
    bad = (length <= 1e-12) & used
    out = np.zeros_like(acc)
    ok = length > 1e-12
    out[ok] = acc[ok] / length[ok, None]
    if bad.any():
        # The first incident face of non-zero area, else +Y.
        fallback = np.tile([0.0, 1.0, 0.0], (nv, 1))
        good_faces = np.flatnonzero(np.linalg.norm(face_normals, axis=1) > 0)[::-1]
        for i in range(3):
            fallback[faces[good_faces, i]] = face_normals[good_faces]
        out[bad] = fallback[bad]
    out[~used] = [0.0, 1.0, 0.0]
    return out, int(bad.sum())


def mesh_from_arrays(vertices, faces, vertex_normals=None, name: str = "mesh") -> Mesh:
    """A :class:`Mesh` from arrays, checked (finite, faces in range, at least one face)."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise DomegaError(f"{name}: vertices must be (V, 3), got {v.shape}")
    if f.size == 0:
        raise DomegaError(f"{name}: the mesh has no faces (a point cloud or an empty scene); give a triangle mesh")
    if f.ndim != 2 or f.shape[1] != 3:
        raise DomegaError(f"{name}: faces must be triangles (F, 3), got {f.shape}")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise DomegaError(f"{name}: {int(bad.sum())} vertices are NaN or infinite (first: vertex {int(np.flatnonzero(bad)[0])}); "
                          "fix or re-export the mesh")
    if f.min() < 0 or f.max() >= len(v):
        raise DomegaError(f"{name}: a face refers to a vertex out of range (0 to {len(v) - 1})")
    fn, area = face_geometry(v, f)
    from_file = vertex_normals is not None
    if from_file:
        vn = np.ascontiguousarray(vertex_normals, dtype=np.float64)
        if vn.shape != v.shape or not np.isfinite(vn).all():
            from_file = False
        else:
            length = np.linalg.norm(vn, axis=1)
            zero = length <= 1e-12
            if zero.any():
                from_file = False  # recompute all: a file with some zero normals is not trusted
            else:
                vn = vn / length[:, None]
    degenerate = 0
    if not from_file:
        vn, degenerate = angle_weighted_normals(v, f, fn)
    return Mesh(v, f, vn, fn, name=name, degenerate_normals=degenerate, degenerate_faces=int((area <= 0).sum()),
                normals_from_file=from_file)


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh file (OBJ, PLY, glTF/GLB; module docstring); a DomegaError naming the file if it cannot."""
    path = Path(path)
    if not path.is_file():
        raise DomegaError(f"--mesh {path}: no such file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise DomegaError(f"--mesh {path}: unknown mesh format {path.suffix!r}; give one of {', '.join(MESH_SUFFIXES)}")
    import trimesh

    # Read the raw vertices first: trimesh's processing would silently drop NaN vertices.
    try:
        loaded = trimesh.load(str(path), process=False, force="scene")
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise DomegaError(f"--mesh {path}: cannot read it as a mesh ({type(exc).__name__}: {exc})") from None
    geoms = [g for g in loaded.dump()] if hasattr(loaded, "dump") else [loaded]
    geoms = [g for g in geoms if isinstance(g, trimesh.Trimesh)]
    if not geoms or sum(len(g.faces) for g in geoms) == 0:
        raise DomegaError(f"--mesh {path}: the file has no faces (a point cloud, lines or an empty scene); "
                          "give a triangle mesh")
    raw = np.concatenate([np.asarray(g.vertices, dtype=np.float64) for g in geoms])
    if not np.isfinite(raw).all():
        bad = ~np.isfinite(raw).all(axis=1)
        raise DomegaError(f"--mesh {path}: {int(bad.sum())} vertices are NaN or infinite (first: vertex "
                          f"{int(np.flatnonzero(bad)[0])}); fix or re-export the mesh")
    has_normals = all(_file_normals(g) is not None for g in geoms)
    parts_v, parts_f, parts_n, base = [], [], [], 0
    for g in geoms:
        normals = _file_normals(g) if has_normals else None
        v, f = np.asarray(g.vertices, dtype=np.float64), np.asarray(g.faces, dtype=np.int64)
        if normals is None:
            v, f = _merge(v, f)
        parts_v.append(v)
        parts_f.append(f + base)
        parts_n.append(normals)
        base += len(v)
    normals = np.concatenate(parts_n) if has_normals and all(n is not None for n in parts_n) else None
    return mesh_from_arrays(np.concatenate(parts_v), np.concatenate(parts_f), normals, name=str(path))


def _file_normals(g):
    """The vertex normals the file carries, or None (trimesh computes them lazily otherwise)."""
    try:
        vn = g._cache["vertex_normals"] if "vertex_normals" in g._cache else None
    except Exception:  # trimesh's cache layout is private: treat anything unexpected as "none"
        vn = None
    return None if vn is None or len(vn) != len(g.vertices) else np.asarray(vn, dtype=np.float64)


def _merge(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge exactly coincident vertices; drop faces that lose an edge to the merge."""
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq, f[keep]
