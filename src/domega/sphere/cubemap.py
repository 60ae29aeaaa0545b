"""The cubemap partition: six faces of N x N texels, exact texel solid angles.

Faces, in index order (CONV-CUBE in ``docs/conventions.md``):

    0 +X, 1 -X, 2 +Y, 3 -Y, 4 +Z, 5 -Z

Each face has a forward axis F, an image-up axis U and an image-right axis R = F x U, chosen so
that a face seen from the centre of the cube is not mirrored and the faces join as a horizontal
cross  ``. +Y . . / -X -Z +X +Z / . -Y . .``  (the same left-to-right order as the lat-long map,
whose left edge is -Z). Side faces have U = +Y; +Y has U = +Z and -Y has U = -Z.

A texel at face coordinates (x, y) in [-1, 1]^2, x to the right and y up, looks along
F + x R + y U. Column c covers x in [-1 + 2c/N, -1 + 2(c+1)/N]; row r (row 0 at the top)
covers y in [1 - 2(r+1)/N, 1 - 2r/N]. Cell index k = face N^2 + r N + c.

Solid angle of a texel: the area element of the face plane at unit distance is
dA / (1 + x^2 + y^2)^{3/2}, whose antiderivative is A(x, y) = atan2(x y, sqrt(x^2 + y^2 + 1)),
so Delta omega = A(x1, y1) - A(x0, y1) - A(x1, y0) + A(x0, y0).
"""

from __future__ import annotations

import numpy as np

from .partition import Partition

FACE_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
FACE_FILE_TAGS = ("px", "nx", "py", "ny", "pz", "nz")

# Rows: forward F, up U, right R = F x U (CONV-CUBE).
_FORWARD = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
_UP = np.array([[0, 1, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [0, 1, 0], [0, 1, 0]], dtype=np.float64)
_RIGHT = np.cross(_FORWARD, _UP)


def face_basis() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the (6, 3) forward, up and right axes of the faces."""
    return _FORWARD.copy(), _UP.copy(), _RIGHT.copy()


def _area_antiderivative(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    # Solid-angle antiderivative of a cube face at unit distance (module docstring).
    return np.arctan2(x * y, np.sqrt(x * x + y * y + 1.0))


class Cubemap(Partition):
    """Six N x N faces."""

    kind = "cubemap"

    def __init__(self, n: int):
        if int(n) < 1:
            raise ValueError(f"cubemap face size must be >= 1, got {n}")
        self.n = int(n)

    @property
    def size(self) -> int:
        return 6 * self.n * self.n

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return (6, self.n, self.n)

    @property
    def spec(self) -> str:
        return f"cubemap:{self.n}"

    def _split(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cells = np.asarray(cells, dtype=np.int64)
        face, rem = np.divmod(cells, self.n * self.n)
        row, col = np.divmod(rem, self.n)
        return face, row, col

    def _texel_bounds(self, row, col):
        h = 2.0 / self.n
        x0 = -1.0 + col * h
        y1 = 1.0 - row * h
        return x0, x0 + h, y1 - h, y1

    def face_point(self, face: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Unit directions looking through face coordinates (x, y) of the given faces."""
        d = _FORWARD[face] + x[..., None] * _RIGHT[face] + y[..., None] * _UP[face]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def directions_of(self, cells: np.ndarray) -> np.ndarray:
        face, row, col = self._split(cells)
        x0, x1, y0, y1 = self._texel_bounds(row, col)
        return self.face_point(face, 0.5 * (x0 + x1), 0.5 * (y0 + y1))

    def solid_angles_of(self, cells: np.ndarray) -> np.ndarray:
        _, row, col = self._split(cells)
        x0, x1, y0, y1 = self._texel_bounds(row, col)
        a = _area_antiderivative
        return a(x1, y1) - a(x0, y1) - a(x1, y0) + a(x0, y0)

    def face_coordinates(self, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(face, x, y) of directions (..., 3): the face hit and the coordinates on it."""
        d = np.asarray(directions, dtype=np.float64)
        axis = np.argmax(np.abs(d), axis=-1)
        major = np.take_along_axis(d, axis[..., None], axis=-1)[..., 0]
        face = 2 * axis + (major < 0)
        depth = np.abs(major)
        x = np.einsum("...k,...k->...", d, _RIGHT[face]) / depth
        y = np.einsum("...k,...k->...", d, _UP[face]) / depth
        return face, x, y

    def locate(self, directions: np.ndarray) -> np.ndarray:
        face, x, y = self.face_coordinates(directions)
        col = np.clip(np.floor((x + 1.0) * 0.5 * self.n).astype(np.int64), 0, self.n - 1)
        row = np.clip(np.floor((1.0 - y) * 0.5 * self.n).astype(np.int64), 0, self.n - 1)
        return face * self.n * self.n + row * self.n + col

    def boundary(self, cell: int, samples_per_edge: int = 8) -> np.ndarray:
        face, row, col = self._split(np.array([cell]))
        x0, x1, y0, y1 = (float(v[0]) for v in self._texel_bounds(row, col))
        s = np.linspace(0.0, 1.0, samples_per_edge, endpoint=False)
        x = np.concatenate([x0 + s * (x1 - x0), np.full_like(s, x1), x1 - s * (x1 - x0), np.full_like(s, x0), [x0]])
        y = np.concatenate([np.full_like(s, y1), y1 - s * (y1 - y0), np.full_like(s, y0), y0 + s * (y1 - y0), [y1]])
        return self.face_point(np.full(x.shape, face[0]), x, y)

    def refined(self, factor: int) -> "Cubemap":
        return Cubemap(self.n * factor)

    def coarse_index(self, fine_cells: np.ndarray, factor: int) -> np.ndarray:
        fn = self.n * factor
        fine_cells = np.asarray(fine_cells, dtype=np.int64)
        face, rem = np.divmod(fine_cells, fn * fn)
        row, col = np.divmod(rem, fn)
        return face * self.n * self.n + (row // factor) * self.n + col // factor


# ---- the KTX / Vulkan cube convention (CONV-KTXCUBE), used by the engine bake and its writers ----
#
# Faces +X, -X, +Y, -Y, +Z, -Z (index 0..5). Texel (row i, column j) of an N x N face has
# s = 2 (j + 1/2) / N - 1, t = 2 (i + 1/2) / N - 1 (row 0 at the top) and looks along
# F + s S + t T, with the forward axis F and the axes S, T of each face below (KTX 2.0 / Vulkan
# cube map face selection, in domega's world frame, +Y up, no handedness flip):
# +X (1, -t, -s), -X (-1, -t, s), +Y (s, 1, t), -Y (s, -1, -t), +Z (s, -t, 1), -Z (-s, -t, -1).

KTX_FACE_NAMES = FACE_NAMES
_KTX_F = _FORWARD.copy()
_KTX_S = np.array([[0, 0, -1], [0, 0, 1], [1, 0, 0], [1, 0, 0], [1, 0, 0], [-1, 0, 0]], dtype=np.float64)
_KTX_T = np.array([[0, -1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [0, -1, 0], [0, -1, 0]], dtype=np.float64)


def ktx_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the (6, 3) axes F, S, T of the KTX faces: a face point (s, t) looks along F + s S + t T."""
    return _KTX_F.copy(), _KTX_S.copy(), _KTX_T.copy()


def ktx_face_point(face, s, t) -> np.ndarray:
    """Unit directions (..., 3) through KTX face coordinates (s, t) in [-1, 1] of ``face`` (CONV-KTXCUBE)."""
    face = np.asarray(face, dtype=np.int64)
    s = np.asarray(s, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    d = _KTX_F[face] + s[..., None] * _KTX_S[face] + t[..., None] * _KTX_T[face]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def ktx_texel_centres(n: int) -> np.ndarray:
    """(6, n, n, 3) unit directions of the texel centres of an n x n KTX cube (CONV-KTXCUBE)."""
    c = (np.arange(n) + 0.5) * (2.0 / n) - 1.0
    t, s = np.meshgrid(c, c, indexing="ij")  # row i -> t, column j -> s
    face = np.arange(6)[:, None, None]
    return ktx_face_point(np.broadcast_to(face, (6, n, n)), np.broadcast_to(s, (6, n, n)), np.broadcast_to(t, (6, n, n)))


def ktx_solid_angles(n: int) -> np.ndarray:
    """(6, n, n) exact solid angles of the texels of an n x n KTX cube; they sum to 4 pi.

    The texel [s0, s1] x [t0, t1] subtends A(s1, t1) - A(s0, t1) - A(s1, t0) + A(s0, t0) with the
    antiderivative A of CONV-CUBE (the area element is symmetric in s and t, so the same A serves).
    """
    e = np.arange(n + 1) * (2.0 / n) - 1.0
    a = _area_antiderivative(e[:, None], e[None, :])  # a[i, j] = A(t_i, s_j)
    sa = a[1:, 1:] - a[:-1, 1:] - a[1:, :-1] + a[:-1, :-1]
    return np.broadcast_to(sa, (6, n, n)).copy()


def ktx_locate(directions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face, s, t) of directions (..., 3): the KTX face hit and the coordinates on it, in [-1, 1].

    The face is that of the major axis (ties: the lower axis x < y < z, as ``argmax``), as in the
    Vulkan / OpenGL cube map selection.
    """
    d = np.asarray(directions, dtype=np.float64)
    axis = np.argmax(np.abs(d), axis=-1)
    major = np.take_along_axis(d, axis[..., None], axis=-1)[..., 0]
    face = 2 * axis + (major < 0)
    depth = np.abs(major)
    s = np.einsum("...k,...k->...", d, _KTX_S[face]) / depth
    t = np.einsum("...k,...k->...", d, _KTX_T[face]) / depth
    return face, s, t


def ktx_texel_of(directions, n: int) -> np.ndarray:
    """Flat texel index face n^2 + i n + j of the n x n KTX texel containing each direction."""
    face, s, t = ktx_locate(directions)
    j = np.clip(np.floor((s + 1.0) * 0.5 * n).astype(np.int64), 0, n - 1)
    i = np.clip(np.floor((t + 1.0) * 0.5 * n).astype(np.int64), 0, n - 1)
    return (face * n + i) * n + j


def ktx_bilinear(faces: np.ndarray, directions, seamless: bool = True) -> np.ndarray:
    """Bilinear lookup of a KTX cube (6, n, n, C) at directions (..., 3), between texel centres.

    ``seamless`` (default): filtered across face edges, as engines sample cubes
    (GL_TEXTURE_CUBE_MAP_SEAMLESS, Vulkan): a tap beyond the face is the texel of the adjacent face
    that holds the tap's texel centre continued on the face's plane (F + s S + t T with |s| or |t|
    > 1), and a tap beyond a corner is the mean of the other three taps (the GL rule for corners).
    ``seamless=False``: clamped to the face's outer texel centres (no filtering across edges).
    """
    faces = np.asarray(faces)
    n = faces.shape[1]
    face, s, t = ktx_locate(directions)
    if not seamless:
        x = np.clip((s + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0)
        y = np.clip((t + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0)
        j0 = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        i0 = np.minimum(np.floor(y).astype(np.int64), max(n - 2, 0))
        j1, i1 = np.minimum(j0 + 1, n - 1), np.minimum(i0 + 1, n - 1)
        fx, fy = (x - j0)[..., None], (y - i0)[..., None]
        top = faces[face, i0, j0] * (1.0 - fx) + faces[face, i0, j1] * fx
        bot = faces[face, i1, j0] * (1.0 - fx) + faces[face, i1, j1] * fx
        return top * (1.0 - fy) + bot * fy
    x = (s + 1.0) * 0.5 * n - 0.5
    y = (t + 1.0) * 0.5 * n - 0.5
    j0 = np.floor(x).astype(np.int64)
    i0 = np.floor(y).astype(np.int64)
    fx, fy = (x - j0)[..., None], (y - i0)[..., None]

    def tap(i, j):
        out_i = (i < 0) | (i > n - 1)
        out_j = (j < 0) | (j > n - 1)
        f2, i2, j2 = face.copy(), i.copy(), j.copy()
        away = out_i | out_j
        if away.any():
            # the tap's texel centre continued on the face's plane, looked up on the cube
            sc = 2.0 * (j[away] + 0.5) / n - 1.0
            tc = 2.0 * (i[away] + 0.5) / n - 1.0
            fa = face[away]
            d = _KTX_F[fa] + sc[..., None] * _KTX_S[fa] + tc[..., None] * _KTX_T[fa]
            g, s2, t2 = ktx_locate(d)
            f2[away] = g
            j2[away] = np.clip(np.floor((s2 + 1.0) * 0.5 * n).astype(np.int64), 0, n - 1)
            i2[away] = np.clip(np.floor((t2 + 1.0) * 0.5 * n).astype(np.int64), 0, n - 1)
        return faces[f2, i2, j2], out_i & out_j

    v00, c00 = tap(i0, j0)
    v01, c01 = tap(i0, j0 + 1)
    v10, c10 = tap(i0 + 1, j0)
    v11, c11 = tap(i0 + 1, j0 + 1)
    # a corner tap (beyond both edges) is the mean of the other three
    for v, c, others in ((v00, c00, (v01, v10, v11)), (v01, c01, (v00, v10, v11)),
                         (v10, c10, (v00, v01, v11)), (v11, c11, (v00, v01, v10))):
        if c.any():
            v[c] = (others[0][c] + others[1][c] + others[2][c]) / 3.0
    top = v00 * (1.0 - fx) + v01 * fx
    bot = v10 * (1.0 - fx) + v11 * fx
    return top * (1.0 - fy) + bot * fy


def ktx_trilinear(mips, directions, lod, seamless: bool = True) -> np.ndarray:
    """Trilinear lookup of a KTX mip chain (list of (6, n_k, n_k, C)) at fractional level ``lod``:
    bilinear (:func:`ktx_bilinear`, seamless by default) in the two levels around it, linear
    between them (lod clamped to the chain)."""
    d = np.asarray(directions, dtype=np.float64)
    lod = np.clip(np.broadcast_to(np.asarray(lod, dtype=np.float64), d.shape[:-1]), 0.0, len(mips) - 1.0)
    lo = np.minimum(np.floor(lod).astype(np.int64), len(mips) - 1)
    f = (lod - lo)[..., None]
    out = np.zeros(d.shape[:-1] + (np.asarray(mips[0]).shape[-1],))
    for k in np.unique(lo):
        m = lo == k
        a = ktx_bilinear(mips[k], d[m], seamless)
        if k + 1 < len(mips):
            a = a * (1.0 - f[m]) + ktx_bilinear(mips[k + 1], d[m], seamless) * f[m]
        out[m] = a
    return out
