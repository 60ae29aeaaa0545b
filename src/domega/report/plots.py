"""Figures of a ``domega compare`` folder (Matplotlib, Agg): what the HTML report and docs show.

* :func:`error_vs_count`: relative L2 error against the light count L (log-log), one panel per
  estimator and one line per light-set method, for one (map, BRDF) pair; the all-cells Eq. 3
  sum (seed Sec. 2) is drawn as a horizontal line, the 1 % target as a dotted one.
* :func:`render_grid` and :func:`error_grid`: the reference sphere next to every approximation
  at the report's count, and their false-colour signed error maps
  (:func:`domega.analysis.metrics.error_image`, a diverging colormap with symmetric limits on a
  symmetric-log scale, so 0.1 %, 1 %, 10 % and 100 % errors are all visible).
* :func:`lights_on_map`: light directions over a lat-long view of the tone-mapped map, markers
  sized by power, and for box light sets the region boundaries (from the lights JSON
  ``labels_rle``, decoded by :func:`domega.selection.load_lights`).
* :func:`ssplus_diagonal`: diag(S S^+) on the sphere as a lat-long image (seed Sec. 3.1, Eq. 20:
  zeros are cells whose lighting and BRDF the approximation never sees).

Every function returns PNG bytes and, given ``path``, also writes them there. No numerics beyond
what a picture needs (scattering pixels, an exposure, colour limits); the measured numbers come
from the harness and the selection module.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm, SymLogNorm
from matplotlib.figure import Figure

from ..analysis.folder import ALL_CELLS, REFERENCE, split_image_key
from ..environment import LUMINANCE_WEIGHTS
from ..estimator.registry import FAMILIES
from ..environment.io import tonemap
from ..files import write_bytes
from ..selection.matrix import BoxSelection, DiracSelection
from ..selection.methods import LIGHT_METHODS
from ..sphere.frame import direction_from_angles, uv_from_direction

#: Fixed colour per row label (light-set method or estimator family), so every figure of a report
#: agrees; read from the registries (each entry carries its colour).
METHOD_COLOURS = {**{m.name: m.colour for m in LIGHT_METHODS.values()},
                  **{f.name: f.colour for f in FAMILIES.values()}}
#: Colours for methods not listed above, picked by a stable hash of the name.
SPARE_COLOURS = ("#bcbd22", "#7f7f7f", "#f7b6d2", "#9edae5", "#c49c94", "#dbdb8d", "#c5b0d5")
#: Error-map limit: |relative error| of 1 (100 %) saturates the colormap.
ERROR_LIMIT = 1.0
#: Below this |relative error| the error-map scale is linear (symlog threshold, 0.1 %).
ERROR_LINEAR_BELOW = 1e-3
DIVERGING = "RdBu_r"


# ---- output ---------------------------------------------------------------------------------

def _finish(fig: Figure, path: str | Path | None, dpi: int = 100) -> bytes:
    """PNG bytes of ``fig`` (and the file at ``path``, written atomically)."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    data = buf.getvalue()
    if path is not None:
        write_bytes(path, data)
    return data


def _colour(method: str) -> str:
    if method in METHOD_COLOURS:
        return METHOD_COLOURS[method]
    return SPARE_COLOURS[sum(method.encode()) % len(SPARE_COLOURS)]


def _wrap(name: str, width: int = 13) -> str:
    """A long name broken into lines of about ``width`` characters after its hyphens and underscores."""
    lines, cur = [], ""
    for part in re.findall(r"[^-_]+[-_]?", name.replace("sec4-filter-", "sec4-")):
        if cur and len(cur + part) > width:
            lines.append(cur)
            cur = part
        else:
            cur += part
    return "\n".join(lines + [cur])


# ---- error against light count --------------------------------------------------------------

def error_vs_count(rows: list[dict], map_name: str, brdf: str, target: float = 0.01,
                   metric: str = "rel_l2", path: str | Path | None = None) -> bytes:
    """Log-log ``metric`` against light count for one (map, BRDF), a panel per estimator."""
    rows = [r for r in rows if r["map"] == map_name and r["brdf"] == brdf]
    flat = [r for r in rows if r["method"] == ALL_CELLS]
    lit = [r for r in rows if r["method"] != ALL_CELLS]
    estimators = list(dict.fromkeys(r["estimator"] for r in lit))
    methods = list(dict.fromkeys(r["method"] for r in lit))
    n = max(1, len(estimators))
    cols = min(4, n)
    nrows = -(-n // cols)
    height = 2.5 * nrows + 1.5  # inches: panels, title, legend below
    fig = Figure(figsize=(3.1 * cols + 0.6, height))
    axes = fig.subplots(nrows, cols, sharex=True, sharey=True, squeeze=False).ravel()
    fig.subplots_adjust(left=0.6 / (3.1 * cols + 0.6), right=0.99, top=1 - 0.75 / height, bottom=1.0 / height,
                        wspace=0.08, hspace=0.25)  # a fixed layout: constrained layout is slow on log axes
    counts = sorted({r["count"] for r in lit}) or [1]
    values = [r[metric] for r in rows if r[metric] > 0]
    lo = min(values + [target]) / 2 if values else target / 10
    hi = max(values + [target]) * 2 if values else 1.0
    handles = {}
    for ax, est in zip(axes, estimators):
        for m in methods:
            pts = sorted((r["count"], r[metric]) for r in lit if r["method"] == m and r["estimator"] == est)
            if not pts:
                continue
            x = [c for c, _ in pts]
            y = [v if v > 0 else np.nan for _, v in pts]  # an exact 0 has no place on a log axis
            (h,) = ax.plot(x, y, "o-", color=_colour(m), ms=3, lw=1.3, label=m)
            handles.setdefault(m, h)
        for r in flat:
            if r[metric] > 0:
                h = ax.axhline(r[metric], color="k", ls="--", lw=0.9, label=f"{r['estimator']} (all {r['count']} cells)")
                handles.setdefault(h.get_label(), h)
        h = ax.axhline(target, color="0.5", ls=":", lw=1.0, label=f"{target:g} target")
        handles.setdefault(h.get_label(), h)
        ax.set_title(est, fontsize=9)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xticks(counts, [str(c) for c in counts], fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", lw=0.3, alpha=0.5)
        ax.set_ylim(lo, hi)
    for ax in axes[len(estimators):]:
        ax.set_visible(False)
    for ax in axes[::cols]:
        ax.set_ylabel(metric.replace("_", " "), fontsize=8)
    for i, ax in enumerate(axes[:len(estimators)]):
        if i + cols >= len(estimators):  # nothing drawn below this panel: label its axis
            ax.tick_params(labelbottom=True)
            ax.set_xlabel("count L (lights, regions or samples)", fontsize=7)
    fig.suptitle(f"{map_name}, {brdf}: error against light count", fontsize=10)
    fig.legend(list(handles.values()), list(handles.keys()), loc="lower center",
               ncol=min(6, len(handles)), fontsize=7, frameon=False)
    return _finish(fig, path)


# ---- spheres: renders and error maps --------------------------------------------------------

def sphere_image(values: np.ndarray, pixels: np.ndarray, shape) -> np.ndarray:
    """Scatter per-point values (P, ...) into an (H, W, ...) image, NaN off the sphere."""
    h, w = (int(s) for s in shape)
    values = np.asarray(values, dtype=np.float64)
    img = np.full((h * w,) + values.shape[1:], np.nan)
    img[np.asarray(pixels, dtype=np.int64)] = values
    return img.reshape((h, w) + values.shape[1:])


def auto_exposure(luminance: np.ndarray, percentile: float = 97.0, level: float = 0.7) -> float:
    """Exposure (stops) putting the ``percentile`` of positive finite luminance at ``level``."""
    lum = np.asarray(luminance, dtype=np.float64)
    lum = lum[np.isfinite(lum) & (lum > 0)]
    if lum.size == 0:
        return 0.0
    return float(np.log2(level / np.percentile(lum, percentile)))


def _grid_layout(names: list[str]) -> tuple[list[str], list[str], dict]:
    """Rows (methods) and columns (estimators) of image keys 'est' or 'method__est'."""
    cells, row_names, col_names = {}, [], []
    for key in names:
        method, est = split_image_key(key)
        method = "all cells" if method == ALL_CELLS else method
        row_names.append(method)
        col_names.append(est)
        cells[(method, est)] = key
    return list(dict.fromkeys(row_names)), list(dict.fromkeys(col_names)), cells


def _sphere_grid(images: dict, pixels, shape, draw, title: str, labels: dict | None,
                 with_reference: bool, colourbar=None) -> Figure:
    """A grid of sphere panels with a fixed layout (inches), axes off: cheap to draw for many panels."""
    keys = [k for k in images if k != REFERENCE]
    row_names, col_names, cells = _grid_layout(keys)
    if with_reference:
        col_names = ["reference"] + col_names
        cells[(row_names[0] if row_names else "all cells", "reference")] = "reference"
        if not row_names:
            row_names = ["all cells"]
    nr, nc = len(row_names), max(1, len(col_names))
    cell, gap, left, top, bottom = 0.95, 0.25, 0.9, 0.95, 0.1  # inches
    right = 1.0 if colourbar else 0.15
    width = left + nc * cell + (nc - 1) * gap * 0.4 + right
    height = top + nr * (cell + gap) + bottom
    fig = Figure(figsize=(width, height))
    step_x = cell + gap * 0.4
    mappable = None
    for i, rname in enumerate(row_names):
        y0 = height - top - (i + 1) * (cell + gap) + gap
        fig.text(0.1 / width, (y0 + cell / 2) / height, _wrap(rname, 16), rotation=90, ha="left", va="center",
                 fontsize=7)
        for j, cname in enumerate(col_names):
            x0 = left + j * step_x
            if i == 0:
                fig.text((x0 + cell / 2) / width, (height - top + 0.08) / height, _wrap(cname),
                         ha="center", va="bottom", fontsize=6.5)
            key = cells.get((rname, cname))
            if key is None:
                continue
            ax = fig.add_axes((x0 / width, y0 / height, cell / width, cell / height))
            ax.set_axis_off()
            m = draw(ax, images[key])
            mappable = mappable or m
            if labels and key in labels:
                ax.text(0.5, -0.02, labels[key], transform=ax.transAxes, ha="center", va="top", fontsize=6.5)
    if colourbar and mappable is not None:
        cax = fig.add_axes(((width - right + 0.15) / width, bottom / height + 0.1, 0.12 / width,
                            max(0.2, (height - top - bottom) / height - 0.2)))
        colourbar(fig, cax, mappable)
    fig.text(0.5, 1.0 - 0.12 / height, title, ha="center", va="top", fontsize=9)
    return fig


def render_grid(images: dict, pixels, shape, title: str = "", labels: dict | None = None,
                exposure: float | None = None, path: str | Path | None = None) -> bytes:
    """Tone-mapped spheres: the reference, then every approximation (rows methods, columns estimators).

    ``images`` maps 'reference', 'estimator' or 'method__estimator' to (P, 3) radiance; all share
    the reference's exposure so brightness differences are real.
    """
    ref = sphere_image(images["reference"], pixels, shape)
    ev = auto_exposure(ref @ LUMINANCE_WEIGHTS) if exposure is None else exposure

    def draw(ax, values):
        img = sphere_image(values, pixels, shape)
        off = np.isnan(img[..., 0])
        rgb = tonemap(np.where(off[..., None], 0.0, img), ev)
        rgb[off] = 255  # white page behind the sphere
        ax.imshow(rgb, interpolation="nearest")
        return None

    fig = _sphere_grid(images, pixels, shape, draw, f"{title} (exposure {ev:+.1f} stops)", labels, True)
    return _finish(fig, path)


def _error_norm(limit: float) -> SymLogNorm:
    return SymLogNorm(linthresh=ERROR_LINEAR_BELOW, linscale=0.5, vmin=-limit, vmax=limit, base=10)


def error_grid(images: dict, pixels, shape, title: str = "", labels: dict | None = None,
               limit: float = ERROR_LIMIT, path: str | Path | None = None) -> bytes:
    """False-colour signed error maps of every approximation, one shared symmetric scale."""
    from ..analysis.metrics import error_image

    ref = np.asarray(images["reference"])
    norm = _error_norm(limit)

    def draw(ax, values):
        return ax.imshow(sphere_image(error_image(values, ref), pixels, shape), cmap=DIVERGING,
                         norm=norm, interpolation="nearest")

    def colourbar(fig, cax, mappable):
        cb = fig.colorbar(mappable, cax=cax, extend="both")
        cb.set_label("(approx - ref) / ref, luminance", fontsize=7)
        cb.ax.tick_params(labelsize=6, which="both")

    fig = _sphere_grid(images, pixels, shape, draw, title, labels, False, colourbar)
    return _finish(fig, path)


# ---- the environment map: light positions and S S^+ ----------------------------------------

def _latlong_view(env, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(cell index (H, W), world directions (H, W, 3)) of a lat-long view of ``env``."""
    height = max(1, width // 2)
    theta = (np.arange(height) + 0.5) * (np.pi / height)
    phi = (np.arange(width) + 0.5) * (2.0 * np.pi / width)
    d = direction_from_angles(theta[:, None], phi[None, :])
    return env.locate(d.reshape(-1, 3)).reshape(height, width), d


def _view_width(env, width: int | None, cap: int = 512) -> int:
    """Pixels across the lat-long view: ``width``, or the map's own width within [64, cap]."""
    if width is not None:
        return int(width)
    w = getattr(env.partition, "width", cap)
    return int(min(cap, max(64, w)))


def _uv_pixels(directions: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    u, v = uv_from_direction(np.asarray(directions, dtype=np.float64))
    return u * width - 0.5, v * (width // 2) - 0.5


def _boundaries(labels_view: np.ndarray) -> np.ndarray:
    """Pixels of a label image whose right or lower neighbour is in another region (u wraps)."""
    edge = labels_view != np.roll(labels_view, -1, axis=1)
    edge[:-1] |= labels_view[:-1] != labels_view[1:]
    return edge


def _draw_lights(ax, env, lights, width: int, exposure: float | None) -> None:
    cells, _ = _latlong_view(env, width)
    rad = env.radiance[cells]
    ev = auto_exposure(rad @ LUMINANCE_WEIGHTS) if exposure is None else exposure
    rgb = tonemap(rad, ev)
    sel = lights.selection
    if isinstance(sel, BoxSelection) and sel.size == env.partition.size:
        edge = _boundaries(sel.labels[cells])
        rgb[edge] = (0, 255, 255)
    ax.imshow(rgb, interpolation="nearest", extent=(-0.5, width - 0.5, width // 2 - 0.5, -0.5))
    x, y = _uv_pixels(lights.directions, width)
    p = np.maximum(lights.power @ LUMINANCE_WEIGHTS, 0.0)
    size = 6.0 + 160.0 * np.sqrt(p / p.max()) if p.max() > 0 else np.full(len(p), 6.0)
    ax.scatter(x, y, s=size, facecolors="#ff3b1f", edgecolors="k", linewidths=0.5, alpha=0.85)
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(width // 2 - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{lights.method}: {lights.count} {sel.kind} lights", fontsize=8)


def lights_on_map(env, lights, width: int | None = None, exposure: float | None = None,
                  title: str | None = None, path: str | Path | None = None) -> bytes:
    """Light directions (markers sized by power) and box regions over the map's lat-long view."""
    w = _view_width(env, width)
    fig = Figure(figsize=(7.0, 3.9), layout="constrained")
    _draw_lights(fig.subplots(), env, lights, w, exposure)
    if title:
        fig.suptitle(title, fontsize=9)
    return _finish(fig, path)


def lights_figure(env, light_sets: list, width: int | None = None, exposure: float | None = None,
                  title: str = "", cols: int = 3, path: str | Path | None = None) -> bytes:
    """:func:`lights_on_map` for several light sets of one map, one panel each."""
    n = max(1, len(light_sets))
    cols = min(cols, n)
    nrows = -(-n // cols)
    w = _view_width(env, width, cap=256)
    height = 2.0 * nrows + 0.5
    fig = Figure(figsize=(3.6 * cols, height))
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.05 / height, top=1 - 0.45 / height, wspace=0.04, hspace=0.22)
    for ax, ls in zip(axes, light_sets):
        _draw_lights(ax, env, ls, w, exposure)
    for ax in axes[len(light_sets):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=9)
    return _finish(fig, path, dpi=90)


def _pinv_label(selection, pinv) -> str:
    if isinstance(selection, DiracSelection):
        return "S S^T (Dirac)"
    if pinv is None:
        return "S_box S_delta^T (Eq. 18)"
    return f"S S^+ ({pinv} filter)"


def _draw_diagonal(ax, env, selection, pinv, width: int):
    diag = selection.diagonal(pinv, env.partition.solid_angles, env.irradiance @ LUMINANCE_WEIGHTS)
    cells, _ = _latlong_view(env, width)
    view = diag[cells]
    positive = diag[diag > 0]
    hi = float(positive.max()) if positive.size else 1.0
    lo = float(positive.min()) if positive.size else 1e-6
    if lo > hi / 10:  # (nearly) one value, e.g. the ones of S S^T: put it at the bright end
        lo = hi / 10
    im = ax.imshow(np.ma.masked_less_equal(view, 0.0), cmap="viridis", norm=LogNorm(vmin=lo, vmax=hi),
                   interpolation="nearest", extent=(-0.5, width - 0.5, width // 2 - 0.5, -0.5))
    ax.set_facecolor("black")  # zeros of the diagonal: lighting and BRDF never seen
    nonzero = np.flatnonzero(diag)
    if 0 < nonzero.size <= 4096:  # isolated cells vanish in the view: mark them
        x, y = _uv_pixels(env.directions[nonzero], width)
        ax.scatter(x, y, s=7, c=np.log10(diag[nonzero]), cmap="viridis", vmin=np.log10(lo), vmax=np.log10(hi),
                   linewidths=0)
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(width // 2 - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{_pinv_label(selection, pinv)}; {nonzero.size} of {diag.size} cells non-zero", fontsize=7)
    return im


def ssplus_diagonal(env, selection, pinv: str | None = "count", width: int | None = None,
                    title: str = "", path: str | Path | None = None) -> bytes:
    """diag(S S^+) per cell as a lat-long image (log colours; black = 0: energy never seen)."""
    w = _view_width(env, width)
    fig = Figure(figsize=(7.0, 3.6), layout="constrained")
    ax = fig.subplots()
    im = _draw_diagonal(ax, env, selection, pinv, w)
    fig.colorbar(im, ax=ax, shrink=0.8, label="diag(S S+)")
    if title:
        fig.suptitle(title, fontsize=9)
    return _finish(fig, path)


def ssplus_figure(env, panels: list[tuple], width: int | None = None, title: str = "", cols: int = 3,
                  path: str | Path | None = None) -> bytes:
    """Several diag(S S^+) pictures of one map; ``panels`` holds (label, selection, pinv)."""
    n = max(1, len(panels))
    cols = min(cols, n)
    nrows = -(-n // cols)
    w = _view_width(env, width, cap=256)
    height = 2.1 * nrows + 0.5
    fig = Figure(figsize=(3.8 * cols, height))
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    fig.subplots_adjust(left=0.01, right=0.97, bottom=0.05 / height, top=1 - 0.5 / height, wspace=0.12, hspace=0.4)
    for ax, (label, sel, pinv) in zip(axes, panels):
        im = _draw_diagonal(ax, env, sel, pinv, w)
        ax.set_title(f"{label}\n{ax.get_title()}", fontsize=7)
        cb = fig.colorbar(im, ax=ax, shrink=0.8)
        cb.ax.tick_params(labelsize=6, which="both")
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=9)
    return _finish(fig, path, dpi=90)
