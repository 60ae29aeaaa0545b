"""Figures for ``docs/conventions.md``: the lat-long mapping and the cubemap crosses.

    python docs/make_figures.py        # writes docs/figures/conventions.png and conventions_ktxcube.png

Every label is placed by domega's own code (``uv_from_direction``, ``Cubemap.locate``,
``cross_from_faces``), so the figure shows what the code does, not what we meant it to do.
Pixels are coloured by their direction, RGB = (1 + d) / 2: red grows towards +X, green towards
+Y, blue towards +Z, so seams between faces are visibly continuous.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from domega.environment.layout import cross_from_faces  # noqa: E402
from domega.sphere import Cubemap, LatLong, uv_from_direction  # noqa: E402
from domega.sphere.cubemap import FACE_NAMES, face_basis  # noqa: E402

OUT = Path(__file__).resolve().parent / "figures"
AXES = {"+X": (1, 0, 0), "-X": (-1, 0, 0), "+Y": (0, 1, 0), "-Y": (0, -1, 0), "+Z": (0, 0, 1), "-Z": (0, 0, -1)}


def direction_colours(directions: np.ndarray) -> np.ndarray:
    """RGB = (1 + d) / 2, darkened a little so white labels read."""
    return 0.15 + 0.7 * (0.5 + 0.5 * directions)


def _axis_label(name: str) -> str:
    return name.replace("-", "\u2212")


def draw_latlong(ax) -> None:
    part = LatLong(256, 128)
    ax.imshow(part.to_image(direction_colours(part.directions)), extent=(0, 1, 1, 0), interpolation="nearest")
    ax.set_aspect(0.5)  # the map is twice as wide as it is high
    # Label each horizontal axis direction where uv_from_direction puts it (CONV-LATLONG).
    for name, d in AXES.items():
        u, v = (float(x) for x in uv_from_direction(np.array(d, dtype=float)))
        if name in ("+Y", "-Y"):
            continue  # a pole is a whole edge of the map, labelled below
        for uu in ([u, 1.0] if u == 0.0 else [u]):
            ha = "left" if uu == 0.0 else "right" if uu == 1.0 else "center"
            ax.plot([uu], [v], "o", color="white", ms=6, mec="black", clip_on=False)
            ax.annotate(_axis_label(name), (uu, v), xytext=(0, 8), textcoords="offset points", ha=ha, va="bottom",
                        color="white", fontsize=12, fontweight="bold")
    for name, v, va in (("+Y", 0.0, "top"), ("-Y", 1.0, "bottom")):
        assert np.isclose(uv_from_direction(np.array(AXES[name], dtype=float))[1], v)
        ax.text(0.5, v + (0.03 if v == 0 else -0.03), f"{_axis_label(name)}: the whole {'top' if v == 0 else 'bottom'} "
                f"edge (v = {v:g})", ha="center", va=va, color="white", fontsize=11, fontweight="bold")
    for u in (0.25, 0.5, 0.75):
        ax.axvline(u, color="white", lw=0.6, alpha=0.6)
    ax.axhline(0.5, color="white", lw=0.6, alpha=0.6)
    ax.set_xticks([0, 0.25, 0.5, 0.75, 1.0])
    ax.set_xlabel("u = atan2(d.x, \u2212d.z) / 2\u03c0   (column i of W covers u in [i/W, (i+1)/W])")
    ax.set_yticks([0, 0.25, 0.5, 0.75, 1.0])
    ax.set_ylabel("v = acos(d.y) / \u03c0")
    ax.set_title("CONV-LATLONG: the lat-long map, as Mitsuba 3's envmap reads it", fontsize=11)


def draw_cross(ax, layout: str) -> None:
    n = 64
    cube = Cubemap(n)
    faces = cube.to_image(direction_colours(cube.directions))
    alpha = np.ones((6, n, n, 1))
    image = cross_from_faces(np.concatenate([faces, alpha], axis=-1), layout)
    ax.imshow(image, interpolation="nearest")
    index = cross_from_faces(cube.to_image(np.arange(cube.size, dtype=float)[:, None] + 1.0), layout)[..., 0]
    _, up, right = face_basis()
    for f, fname in enumerate(FACE_NAMES):
        # Where this face sits in the cross, from the cell index image.
        rows, cols = np.nonzero((index >= f * n * n + 1) & (index <= (f + 1) * n * n))
        r0, c0 = rows.min(), cols.min()
        ax.add_patch(plt.Rectangle((c0 - 0.5, r0 - 0.5), n, n, fill=False, ec="white", lw=1.2))
        # The face's image-right and image-up axes as drawn: found by locating F + 0.7 R and F + 0.7 U.
        centre = np.array([r0 + n / 2 - 0.5, c0 + n / 2 - 0.5])
        ax.text(centre[1], centre[0], _axis_label(fname), ha="center", va="center", color="white", fontsize=13,
                fontweight="bold")
        fwd = np.array(AXES[fname], dtype=float)
        for vec, colour in ((right[f], "white"), (up[f], "yellow")):
            k = int(cube.locate(fwd + 0.7 * vec)) + 1
            rr, cc = np.argwhere(index == k)[0]
            start = centre + 0.18 * (np.array([rr, cc]) - centre)
            ax.annotate("", xy=(cc, rr), xytext=(start[1], start[0]),
                        arrowprops=dict(arrowstyle="->", color=colour, lw=1.3))
            label = next(a for a, v in AXES.items() if np.allclose(v, vec))
            ax.text(cc, rr, _axis_label(label), color=colour, fontsize=8, ha="center", va="center",
                    bbox=dict(boxstyle="round,pad=0.1", fc="black", ec="none", alpha=0.5))
    ax.set_xticks([])
    ax.set_yticks([])
    shape = "4N x 3N" if layout == "cross-h" else "3N x 4N, +Z turned 180\u00b0"
    ax.set_title(f"CONV-CUBE: {layout} ({shape})", fontsize=11)


def draw_ktx(path: Path) -> Path:
    """CONV-KTXCUBE: the six KTX/Vulkan faces in file order, each drawn as stored (row 0 at the
    top), coloured by ``ktx_texel_centres``; labels mark where each world axis lands on the face
    (found with ``ktx_locate``) and the corner texel (0, 0)."""
    from domega.sphere.cubemap import ktx_locate, ktx_texel_centres

    n = 32
    faces = direction_colours(ktx_texel_centres(n))
    fig, axes = plt.subplots(1, 6, figsize=(13, 2.9))
    for f, ax in enumerate(axes):
        ax.imshow(faces[f], extent=(-1, 1, 1, -1), interpolation="nearest")  # s right, t down
        for name, vec in AXES.items():
            v = np.array(vec, dtype=float)
            # an axis lies on face f when it is the face's own centre; else mark the edge it points to
            probe = ktx_texel_centres(1)[f, 0, 0] + 0.9 * v
            pf, ps, pt = ktx_locate(probe)
            if int(pf) == f and abs(v @ ktx_texel_centres(1)[f, 0, 0]) < 0.5:
                ax.text(float(ps) * 0.8, float(pt) * 0.8, _axis_label(name), color="white", ha="center",
                        va="center", fontsize=9, fontweight="bold")
        ax.text(-0.9, -0.85, "(0,0)", color="yellow", fontsize=7, va="top")
        ax.set_title(f"{f}: {_axis_label(FACE_NAMES[f])}", fontsize=10)
        ax.set_xlabel("s = 2(j + ½)/N − 1 →", fontsize=7)
        ax.set_ylabel("← t (row 0 at the top)", fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("CONV-KTXCUBE: KTX2 / Vulkan face order and orientation (+X (1,−t,−s), −X (−1,−t,s), "
                 "+Y (s,1,t), −Y (s,−1,−t), +Z (s,−t,1), −Z (−s,−t,−1))", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> Path:
    OUT.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(11, 10.5))
    grid = fig.add_gridspec(2, 2, height_ratios=[1.0, 1.25], width_ratios=[4, 3])
    draw_latlong(fig.add_subplot(grid[0, :]))
    draw_cross(fig.add_subplot(grid[1, 0]), "cross-h")
    draw_cross(fig.add_subplot(grid[1, 1]), "cross-v")
    fig.text(0.5, 0.01, "World frame: right-handed, +Y up. Colour = (1 + d)/2: red +X, green +Y, blue +Z. "
             "Arrows on each face: image right (white) and image up (yellow) as world axes.",
             ha="center", fontsize=9)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    path = OUT / "conventions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    draw_ktx(OUT / "conventions_ktxcube.png")
    return path


if __name__ == "__main__":
    print(main())
