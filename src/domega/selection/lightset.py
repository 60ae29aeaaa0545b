"""Light sets: L directional lights with the power, extent and spread of the region they stand for.

``power`` is irradiance at normal incidence, W m^-2 (radiance x sr): the region's
sum of R^Delta (seed Eq. 12), so a directional light of that power reproduces the region's
contribution to a surface that faces it. A box light also carries its region's energy as up to
four anisotropic Gaussian lobes (``Lobes``, docs/conventions.md CONV-LOBES), which ``sg-extent``
integrates the BRDF against. Exports:

* ``lights.json`` (domega's own format, read back by ``domega render --lights``), each box light
  with its ``lobes`` (direction, tangent, sigma in rad, power);
* glTF ``KHR_lights_punctual`` directional lights: ``intensity`` is in lux (lm m^-2). domega's
  power is radiometric (W m^-2) in linear RGB; the exporter writes ``color`` = power / max(power)
  and ``intensity`` = max(power) x ``lux_per_unit`` (default 1: one radiance unit of the map is
  taken as 1 nit, i.e. a scene-referred map, so W m^-2 map to lux numerically). A light points
  along its local -Z: the node's rotation turns -Z to -direction (towards the surface).
* a Mitsuba 3 scene dict of ``directional`` emitters, whose ``irradiance`` is exactly ``power``
  (Mitsuba's directional emitter takes irradiance on a surface facing it) and whose ``direction``
  is the direction of travel, -direction.

Weights of a Dirac set (``LightSet.weights``, ``domega lights --weights``):

* ``transpose`` (the default, seed Eq. 16 with S^+ = S_delta^T, Sec. 3.1): a light carries only
  its own cell's R^Delta (times the Monte Carlo weight 1 / (L p) for ``importance``). Right for
  measuring what Eq. 16 loses; exported, such a set keeps about L / K of the map's power;
* ``voronoi``: a light carries the R^Delta summed over its Voronoi region on the sphere (every
  cell goes to its nearest light direction, ``dirac.voronoi_labels``), so the set carries the
  whole map's power. As a selection this is S_box of the Voronoi regions with the Dirac
  pseudo-inverse S_delta^T at the lights' cells (seed Eq. 18's form, with the representative
  being the light's own cell), so the S S^+ diagnostics, ``eq18-box-point`` and the Sec. 4
  filters apply to it, and Eq. 16 at the light directions equals Eq. 18.

Box sets record ``region`` (their regions' power). A lights.json also records the map it was
built on (``source``: partition, cell count, layout, yaw and rotation, negative policy and a
blake2b hash of the radiance); :func:`load_lights` warns when the map it is used with differs.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..environment import LUMINANCE_WEIGHTS
from ..errors import DomegaError, DomegaWarning
from .matrix import BoxSelection, DiracSelection, Selection


#: a cell is in a region's bright lobe when its radiance exceeds this multiple of the region's mean
#: radiance (CONV-LOBES; 2 measured best of 2, 4, 8 on the 12 shared maps)
LOBE_SPLIT = 2.0
#: a lights.json light's lobe powers must sum to its ``power`` within this relative tolerance
#: (both are sums of the same cells in float64, written exactly: 1e-9 leaves room for rounding
#: only, so a light whose power was edited without its lobes is caught)
LOBE_POWER_RTOL = 1e-9
#: unit vectors read from lights.json: |norm - 1| and |direction . tangent| at most this
LOBE_UNIT_ATOL = 1e-6
#: a light's ``direction`` read from lights.json: |norm - 1| at most this (domega writes them to
#: float64 rounding; 1e-6 admits hand-edited files with six decimals and catches a scaled vector,
#: which scales every cosine and BRDF argument: ten times too long made the image ten times too bright)
DIRECTION_UNIT_ATOL = 1e-6
#: the weights a light set can carry (module docstring); ``--weights`` picks one of the first two
WEIGHTS = ("transpose", "voronoi", "region")
#: ``domega lights`` warns when a set carries less than this fraction of the map's power (luminance)
WEAK_POWER_FRACTION = 0.5
#: two maps' rotations (to_world) are the same when no entry differs by more than this
ROTATION_ATOL = 1e-9


@dataclass(frozen=True, eq=False)
class Lobes:
    """The energy of each light's region as anisotropic Gaussian lobes (CONV-LOBES).

    Lobe i belongs to light ``light[i]`` (ascending); its energy is a Gaussian in the tangent
    plane of ``direction`` (log map), standard deviations ``sigma`` (rad; major, minor) along
    ``tangent`` and ``direction x tangent``. A light's lobes sum to its power.
    """

    light: np.ndarray  # (n,) int64, owning light, ascending
    direction: np.ndarray  # (n, 3) unit, world frame: the lobe's energy centroid
    tangent: np.ndarray  # (n, 3) unit, orthogonal to direction: the major axis
    sigma: np.ndarray  # (n, 2) rad, sigma[:, 0] >= sigma[:, 1] >= 0
    power: np.ndarray  # (n, 3) W m^-2

    def __post_init__(self):
        # Own, typed, read-only copies: one instance is shared by every estimate of its light set.
        for name, dtype, width in (("light", np.int64, None), ("direction", np.float64, 3), ("tangent", np.float64, 3),
                                   ("sigma", np.float64, 2), ("power", np.float64, 3)):
            a = np.array(getattr(self, name), dtype=dtype)
            if a.shape != ((len(self.light),) if width is None else (len(self.light), width)):
                raise ValueError(f"Lobes.{name} has shape {a.shape} for {len(self.light)} lobes")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def of(self, i: int) -> slice:
        """The lobes of light i."""
        lo, hi = np.searchsorted(self.light, [i, i + 1])
        return slice(int(lo), int(hi))


@dataclass(frozen=True, eq=False)
class LightSet:
    """L lights and the selection they came from."""

    directions: np.ndarray  # (L, 3) unit, world frame, towards the light
    power: np.ndarray  # (L, 3) W m^-2
    solid_angle: np.ndarray  # (L,) sr, of the region (of the sampled cell for Dirac lights)
    spread: np.ndarray  # (L,) rad, energy-weighted RMS angle from the direction
    selection: Selection
    method: str
    partition: str
    model: str
    env_power: np.ndarray  # (3,) sum R^Delta of the map
    params: dict = field(default_factory=dict)
    #: (L,) concentration kappa of a von Mises-Fisher (spherical Gaussian) lobe fitted to the
    #: region's energy by moments; inf for a point (Dirac light or single cell)
    sharpness: np.ndarray | None = None
    #: the region's energy as lobes (box sets); None for Dirac sets and old lights.json files
    lobes: Lobes | None = None
    #: what each light's power is (``WEIGHTS``; module docstring); None: not recorded (old files)
    weights: str | None = None
    #: the map the set was built on (``map_record``); None: not recorded (old files)
    source: dict | None = None

    def __post_init__(self):
        if self.sharpness is None:
            object.__setattr__(self, "sharpness", np.full(len(self.directions), np.inf))

    @property
    def count(self) -> int:
        return len(self.directions)

    @property
    def total_power(self) -> np.ndarray:
        return self.power.sum(axis=0)

    @property
    def power_fraction(self) -> float:
        """Luminance of the set's power over the map's; nan for a map without power."""
        ref = float(np.asarray(self.env_power) @ LUMINANCE_WEIGHTS)
        return float(self.total_power @ LUMINANCE_WEIGHTS) / ref if ref > 0 else math.nan

    def weak_power_warning(self) -> str | None:
        """Why this set carries under WEAK_POWER_FRACTION of the map's power and what to use, or None."""
        f = self.power_fraction
        if not f < WEAK_POWER_FRACTION:
            return None
        what = f"the {self.count} {self.method} lights carry {f:.2%} of the map's power (luminance)"
        if isinstance(self.selection, DiracSelection):
            return (what + ": these point samples keep only their own cells' power (seed Sec. 3.1, S+ = S^T), "
                    "right for measuring Eq. 16's loss, but exported to glTF or Mitsuba they render that much too "
                    "dark; use --weights voronoi (each light carries its Voronoi region's power) or a box method "
                    "such as --method median_cut")
        return what + "; exported to glTF or Mitsuba they render that much too dark"

    def to_dict(self) -> dict:
        sel = self.selection
        lights = []
        cells_per_light = None  # a box set's cells per light, counted on first use
        runs = None  # a box set's labels as [value, length] runs (labels_rle)
        for i in range(self.count):
            d = {
                "direction": [float(v) for v in self.directions[i]],
                "power": [float(v) for v in self.power[i]],
                "solid_angle": float(self.solid_angle[i]),
                "spread": float(self.spread[i]),
                "sharpness": float(self.sharpness[i]) if np.isfinite(self.sharpness[i]) else None,
            }
            if isinstance(sel, DiracSelection):
                d["cell"] = int(sel.cells[i])
            else:
                if self.weights == "voronoi":  # a Dirac light: its cell, as for transpose weights
                    d["cell"] = int(sel.representative[i])
                d["representative_cell"] = int(sel.representative[i])
                if cells_per_light is None:  # from the labels' runs (one pass over them), not one pass per light
                    runs = _runs(sel.labels)
                    cells_per_light = (np.bincount(runs[:, 0], weights=runs[:, 1], minlength=self.count).astype(np.int64)
                                       if self.count <= 4096 else ())  # exact: float64 counts up to 2^53
                d["cells"] = int(cells_per_light[i]) if self.count <= 4096 else None
            if self.lobes is not None:
                lb, j = self.lobes, self.lobes.of(i)
                d["lobes"] = [{"direction": lb.direction[q].tolist(), "tangent": lb.tangent[q].tolist(),
                               "sigma": lb.sigma[q].tolist(), "power": lb.power[q].tolist()}
                              for q in range(j.start, j.stop)]
            lights.append(d)
        out = {
            "lights": lights,
            "method": self.method,
            "count": self.count,
            "env_power": [float(v) for v in self.env_power],
            "partition": self.partition,
            "model": self.model,
            "kind": sel.kind,
            "units": {"power": "W m^-2 (irradiance at normal incidence = radiance x sr)", "solid_angle": "sr", "spread": "rad",
                      "lobes": "direction, tangent: unit vectors; sigma: rad; power: W m^-2"},
            "params": self.params,
        }
        if self.weights is not None:
            out["weights"] = self.weights
        if self.source is not None:
            out["source"] = self.source
        if isinstance(sel, BoxSelection):
            out["labels_rle"] = (_runs(sel.labels) if runs is None else runs).ravel().tolist()
        return out

    def save(self, path: str | Path) -> Path:
        from ..files import write_text

        return write_text(path, json.dumps(self.to_dict()))

    def to_gltf(self, lux_per_unit: float = 1.0) -> dict:
        """A glTF 2.0 document with one KHR_lights_punctual directional light per light."""
        lights, nodes = [], []
        for i in range(self.count):
            p = self.power[i]
            peak = float(max(p.max(), 0.0))
            color = (p / peak).tolist() if peak > 0 else [0.0, 0.0, 0.0]
            lights.append({"type": "directional", "color": color, "intensity": peak * lux_per_unit, "name": f"light{i}"})
            nodes.append({"name": f"light{i}", "rotation": _quat_from_to([0.0, 0.0, -1.0], -self.directions[i]),
                          "extensions": {"KHR_lights_punctual": {"light": i}}})
        return {
            "asset": {"version": "2.0", "generator": "domega"},
            "extensionsUsed": ["KHR_lights_punctual"],
            "extensions": {"KHR_lights_punctual": {"lights": lights}},
            "nodes": nodes,
            "scenes": [{"nodes": list(range(len(nodes)))}],
            "scene": 0,
        }

    def to_mitsuba(self) -> dict:
        """Mitsuba 3 scene-dict entries: one ``directional`` emitter per light."""
        out = {}
        for i in range(self.count):
            out[f"light{i}"] = {
                "type": "directional",
                "direction": (-self.directions[i]).tolist(),
                "irradiance": {"type": "rgb", "value": self.power[i].tolist()},
            }
        return out


def _quat_from_to(a, b) -> list[float]:
    """Unit quaternion (x, y, z, w) rotating unit vector a onto unit vector b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(a @ b)
    if c < -1 + 1e-12:  # opposite: turn pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return [*axis.tolist(), 0.0]
    v = np.cross(a, b)
    q = np.array([*v, 1.0 + c])
    return (q / np.linalg.norm(q)).tolist()


def _runs(labels: np.ndarray) -> np.ndarray:
    """(runs, 2) int64 [value, length] of per-cell region labels (``_stats.label_runs``): ``labels_rle``
    is its rows in order, [value, length, value, length, ...]."""
    from ._stats import label_runs

    return label_runs(np.ascontiguousarray(labels, dtype=np.int64))


def region_lights(labels: np.ndarray, count: int, env, method: str, model: str = "box",
                  power_irradiance: np.ndarray | None = None, params: dict | None = None,
                  energy: np.ndarray | None = None, rects: np.ndarray | None = None) -> LightSet:
    """A box light set from per-cell region labels (every region must hold a cell).

    direction = energy centroid (luminance of R^Delta) of the region, or its solid-angle
    centroid if it has no energy; power = sum R^Delta (or ``power_irradiance`` when a method
    deliberately uses other weights); spread = energy-weighted RMS angle to the direction.
    ``energy``: max(0, luminance of R^Delta) per cell (``positive_luminance(env.radiance,
    solid_angles)``) when the caller has it already (``regions.split_map``'s), so it is not
    computed twice; used only without ``power_irradiance`` and when the map's R^Delta is not formed.
    ``rects``: (count, 4) [u0, u1, v0, v1], region r being the cells of columns u0..u1-1 and rows
    v0..v1-1 of a lat-long map in its own frame (``regions.split_map``'s), so the passes visit the
    rectangles instead of reading every cell's label (the same sums; used only when every region's
    cell count is its rectangle's area).
    """
    from ..environment.envmap import positive_luminance
    from ._stats import (cell_geometry, cell_irradiance, lobe_axes, lobe_covariance, principal_axes, region_owners,
                         region_pass_centroids, region_pass_lobes, region_pass_moments, region_pass_spread,
                         region_pass_sums)

    labels = np.ascontiguousarray(labels, dtype=np.int64)
    k = env.partition.size
    chunks = _chunks(count, rects is not None)
    counted = region_owners(labels, count, chunks) if labels.shape == (k,) else None
    if counted is None:
        raise DomegaError(f"{method}: region labels must be {k} integers in [0, {count})")
    n, owner = counted
    if np.any(n == 0):
        raise DomegaError(f"{method}: produced {int(np.count_nonzero(n))} non-empty regions, {count} were asked")
    sa = np.ascontiguousarray(env.partition.solid_angles)
    # Directions and R^Delta cell by cell where the map allows (a lat-long grid in its own frame:
    # per-row/column tables, radiance x dw), with the bits of env.directions and env.irradiance.
    if env.partition.grid_shape(env.to_world) is not None and "directions" not in env.__dict__:
        geo = cell_geometry(partition=env.partition)
    else:
        geo = cell_geometry(env.directions)
    if power_irradiance is not None:
        ev = cell_irradiance(power_irradiance)
        lum = positive_luminance(power_irradiance)
    elif "irradiance" in env.__dict__:
        ev = cell_irradiance(env.irradiance)
        lum = positive_luminance(env.irradiance)
    else:
        ev = cell_irradiance(env.radiance, sa)
        lum = positive_luminance(env.radiance, sa) if energy is None else energy
    rects = _rectangles(rects, n, geo)
    if len(rects) == 0 and chunks > _chunks(count, False):  # refused rectangles: every chunk reads every label
        chunks = _chunks(count, False)
        n, owner = region_owners(labels, count, chunks)
    # Five fused passes over the cells on every core, with the bits of the serial region_stats,
    # region_spread and lobe_moments (_stats, "the fused, parallel passes").
    power, omega, lum_sum, first = region_pass_sums(labels, rects, geo, ev, lum, sa, owner, chunks)
    c, wsum, c1, wsum1 = region_pass_centroids(labels, rects, geo, lum, sa, lum_sum, omega, LOBE_SPLIT, owner, chunks)
    norm = np.linalg.norm(c, axis=1)
    # vMF fit by moments: mean resultant length rbar, kappa ~ rbar (3 - rbar^2) / (1 - rbar^2)
    # (Banerjee et al. 2005, "Clustering on the Unit Hypersphere using von Mises-Fisher Distributions").
    rbar = np.clip(norm / wsum, 0.0, 1.0)
    with np.errstate(divide="ignore"):
        kappa = np.where(rbar < 1.0 - 1e-13, rbar * (3.0 - rbar * rbar) / (1.0 - rbar * rbar), np.inf)
    # A region symmetric about the origin has no centroid direction: use its first cell's.
    first_dir = env.partition.directions_of(first) if geo[1] > 0 else geo[0][first]  # geo[1] > 0: the map's own frame
    c = np.ascontiguousarray(np.where(norm[:, None] > 1e-12, c / np.maximum(norm, 1e-300)[:, None], first_dir))
    # The lobes (CONV-LOBES): each region's bright part and the rest, each cut across its major axis.
    z1, t1, b1 = lobe_axes(c1, np.repeat(c, 2, axis=0))
    s2, rep, mom1 = region_pass_spread(labels, rects, geo, lum, sa, lum_sum, omega, LOBE_SPLIT, c, z1, t1, b1,
                                       owner, chunks)
    axis1, _ = principal_axes(lobe_covariance(mom1, wsum1), t1, b1)
    n4, power4, c4, wsum4 = region_pass_lobes(labels, rects, geo, ev, lum, sa, lum_sum, omega, LOBE_SPLIT, axis1,
                                              owner, chunks)
    z4, t4, b4 = lobe_axes(c4, np.repeat(z1, 2, axis=0))
    mom4 = region_pass_moments(labels, rects, geo, lum, sa, lum_sum, omega, LOBE_SPLIT, axis1, z4, t4, b4, owner,
                               chunks)
    tangent, sigma = principal_axes(lobe_covariance(mom4, wsum4), t4, b4)
    keep = n4 > 0
    lobes = Lobes(np.flatnonzero(keep) // 4, z4[keep], tangent[keep], sigma[keep], power4[keep])
    spread = np.sqrt(s2 / wsum)
    spread[n == 1] = 0.0  # a single cell is a point: no rounding noise
    # rep: the region's cell nearest the light direction, for Eq. 18's S_delta.
    sel = BoxSelection(k, count, labels=labels, representative=rep)
    return LightSet(c, power, omega, spread, sel, method, env.partition.spec, model, env.power.copy(), params or {},
                    sharpness=kappa, lobes=lobes, weights="region")


def _rectangles(rects, n, geo) -> np.ndarray:
    """``rects`` as the passes take them: (count, 4) int64 when they hold the regions of a lat-long
    map in its own frame (``geo[1]`` its width) and each has its region's cell count, else (0, 4)."""
    none = np.zeros((0, 4), dtype=np.int64)
    if rects is None or geo[1] <= 0:
        return none
    rects = np.ascontiguousarray(rects, dtype=np.int64)
    if rects.shape != (len(n), 4) or not np.array_equal((rects[:, 1] - rects[:, 0]) * (rects[:, 3] - rects[:, 2]), n):
        return none
    return rects


def _chunks(count: int, rectangles: bool) -> int:
    """Chunks of the parallel region passes (the results do not depend on it): one per Numba thread, at
    most one per region, and at most 4 when every chunk reads every cell's label (no rectangles)."""
    import numba

    return max(1, min(int(numba.get_num_threads()), count, 1 << 30 if rectangles else 4))


def dirac_lights(cells: np.ndarray, env, method: str, weights: np.ndarray | None = None,
                 params: dict | None = None) -> LightSet:
    """A Dirac light set: light l samples cell ``cells[l]`` (seed Eq. 14), power R^Delta_k w_l."""
    cells = np.asarray(cells, dtype=np.int64)
    w = np.ones(len(cells)) if weights is None else np.asarray(weights, dtype=np.float64)
    power = env.irradiance[cells] * w[:, None]  # seed Eq. 16: the reduced lighting R^Delta S
    sel = DiracSelection(env.partition.size, len(cells), cells=cells, weights=None if weights is None else w)
    return LightSet(env.directions[cells].copy(), power, env.partition.solid_angles[cells].copy(),
                    np.zeros(len(cells)), sel, method, env.partition.spec, "box", env.power.copy(), params or {},
                    weights="transpose")


def voronoi_lights(cells: np.ndarray, env, method: str, params: dict | None = None) -> LightSet:
    """Dirac lights at ``cells`` that carry their Voronoi regions' power (``--weights voronoi``).

    Light l points at cell ``cells[l]``'s centre; every cell of the map goes to the light
    direction nearest it on the sphere (``dirac.voronoi_labels``), and light l's power is the sum
    of R^Delta over its region (seed Eq. 12, exact Delta omega), its ``solid_angle`` the region's.
    The selection is S_box of the regions with S_delta at the lights' cells (module docstring), so
    the lights' powers sum to the map's power exactly (up to float64 summation order). A cell
    listed twice (``importance``) gives co-located lights: the first carries the region, the
    others zero power. The lights stay points: spread is the energy-weighted RMS angle of the
    region about the light (reported), sharpness inf, no lobes.
    """
    from ._stats import cell_geometry, cell_irradiance, region_spread, region_stats
    from .dirac import voronoi_labels

    cells = np.ascontiguousarray(cells, dtype=np.int64)
    count, k = len(cells), env.partition.size
    d = np.ascontiguousarray(env.directions)
    labels = voronoi_labels(env, d[cells])
    sa = np.ascontiguousarray(env.partition.solid_angles)
    e = np.ascontiguousarray(env.irradiance)
    lum = np.maximum(e @ LUMINANCE_WEIGHTS, 0.0)
    geo = cell_geometry(d)
    _, power, omega, _, wsum, lum_sum, _ = region_stats(labels, geo, cell_irradiance(e), lum, sa, count)  # seed Eq. 17: R^Delta S_box
    s2, _ = region_spread(labels, geo, lum, sa, lum_sum, np.ascontiguousarray(d[cells]), count)
    spread = np.sqrt(np.divide(s2, wsum, out=np.zeros(count), where=wsum > 0))
    sel = BoxSelection(k, count, labels=labels, representative=cells.copy())
    return LightSet(d[cells].copy(), power, omega, spread, sel, method, env.partition.spec, "box", env.power.copy(),
                    params or {}, weights="voronoi")


def yaw_of(to_world: np.ndarray) -> float | None:
    """The yaw in degrees of a rotation about +Y (``sphere.rotation_yaw``), or None for any other rotation."""
    m = np.asarray(to_world, dtype=np.float64)
    about_y = np.abs(m[1] - [0.0, 1.0, 0.0]).max() <= ROTATION_ATOL and np.abs(m[:, 1] - [0.0, 1.0, 0.0]).max() <= ROTATION_ATOL
    return float(np.degrees(np.arctan2(m[0, 2], m[0, 0]))) if about_y else None


def map_record(env) -> dict:
    """What a lights.json records of the map it was built on (``LightSet.source``)."""
    return {
        "name": env.name,
        "partition": env.partition.spec,
        "cells": int(env.partition.size),
        "layout": env.report.get("layout"),
        "yaw": yaw_of(env.to_world),
        "to_world": env.to_world.tolist(),
        "negative": env.report.get("negative_policy"),
        "radiance_blake2b": env.radiance_hash,
    }


def map_differences(source: dict | None, env) -> list[str]:
    """What differs between the map a light set records (``source``) and ``env``, as phrases.

    When both radiance hashes are known and equal, the cells hold the same lighting whatever the
    layout or ``--negative`` policy (a map without negative pixels reads the same under every
    policy): then only the rotation can differ.
    """
    if not source:
        return []
    here = map_record(env)
    same = source.get("radiance_blake2b") is not None and source["radiance_blake2b"] == here["radiance_blake2b"]
    out = []
    for key, what in (("partition", "size"), ("layout", "layout"), ("negative", "--negative policy")):
        if same and key != "partition":
            continue
        if source.get(key) is not None and here[key] is not None and source[key] != here[key]:
            out.append(f"{what} {source[key]} (this map: {here[key]})")
    if source.get("to_world") is not None and np.abs(np.asarray(source["to_world"]) - env.to_world).max() > ROTATION_ATOL:
        a, b = source.get("yaw"), here["yaw"]
        out.append(f"yaw {a:g} deg (this map: {b:g} deg)" if a is not None and b is not None else
                   "rotation (to_world)")
    if source.get("radiance_blake2b") is not None and source["radiance_blake2b"] != here["radiance_blake2b"]:
        out.append("radiance (content hash)")
    return out


def check_map(lights: LightSet, env, where: str = "the light set") -> None:
    """Warn (DomegaWarning) when ``lights`` was built on a map other than ``env``, naming what differs."""
    diff = map_differences(lights.source, env)
    if diff:
        name = lights.source.get("name") or "?"
        warnings.warn(f"{where}: built on another map ({name}): {'; '.join(diff)}; its lights stand for that map's "
                      "lighting, not this one's (rebuild them with `domega lights` on this map)", DomegaWarning,
                      stacklevel=3)


def _read_lobes(path: Path, lights: list, power: np.ndarray) -> Lobes | None:
    """The ``lobes`` of every light of a lights.json, validated; None when no light has them."""
    has = [isinstance(l_, dict) and "lobes" in l_ for l_ in lights]
    if not any(has):
        return None
    if not all(has):
        raise DomegaError(f"{path}: {sum(has)} of {len(lights)} lights carry \"lobes\" (light {has.index(False)} "
                          f"does not); either every light has them or none (rebuild it with `domega lights`)")
    owner, cols = [], {"direction": [], "tangent": [], "sigma": [], "power": []}
    for i, l_ in enumerate(lights):
        if not isinstance(l_["lobes"], list):
            raise DomegaError(f"{path}: light {i}: \"lobes\" must be a list")
        for q, lobe in enumerate(l_["lobes"]):
            for key, width in (("direction", 3), ("tangent", 3), ("sigma", 2), ("power", 3)):
                v = lobe.get(key) if isinstance(lobe, dict) else None
                if not isinstance(v, list) or len(v) != width:
                    raise DomegaError(f"{path}: light {i}, lobe {q}: \"{key}\" must be a list of {width} numbers")
                cols[key].append(v)
            owner.append(i)
    light = np.array(owner, dtype=np.int64)
    z, t, sigma, lp = (np.array(cols[k], dtype=np.float64).reshape(-1, w)
                       for k, w in (("direction", 3), ("tangent", 3), ("sigma", 2), ("power", 3)))

    def first_bad(bad, what):
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            raise DomegaError(f"{path}: light {owner[j]}, lobe {j - owner.index(owner[j])}: {what}")

    first_bad(~np.all(np.isfinite(np.concatenate([z, t, sigma, lp], axis=1)), axis=1), "values must be finite")
    first_bad(np.abs(np.linalg.norm(z, axis=1) - 1.0) > LOBE_UNIT_ATOL, "\"direction\" is not a unit vector")
    first_bad(np.abs(np.linalg.norm(t, axis=1) - 1.0) > LOBE_UNIT_ATOL, "\"tangent\" is not a unit vector")
    first_bad(np.abs(np.einsum("ik,ik->i", z, t)) > LOBE_UNIT_ATOL, "\"tangent\" is not orthogonal to \"direction\"")
    first_bad(np.any(sigma < 0.0, axis=1), "\"sigma\" must be >= 0")
    # The lobes are the light's power spread out: they must add up to it (CONV-LOBES).
    total = np.zeros_like(power)
    np.add.at(total, light, lp)
    scale = np.abs(power)
    np.add.at(scale, light, np.abs(lp))
    off = np.abs(total - power) > LOBE_POWER_RTOL * scale
    if np.any(off):
        i = int(np.flatnonzero(off.any(axis=1))[0])
        raise DomegaError(f"{path}: light {i}'s lobes sum to power {total[i].tolist()}, but its \"power\" is "
                          f"{power[i].tolist()}; scale the lobes' \"power\" with the light's, or remove \"lobes\" "
                          f"from every light (sg-extent then uses each light's single vMF lobe)")
    return Lobes(light, z, t, sigma, lp)


class _Reader:
    """Typed access to a parsed lights.json: every bad value is a DomegaError naming the file."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, what: str):
        raise DomegaError(f"{self.path}: {what}")

    def number(self, v, where: str, lo: float = -math.inf) -> float:
        """A JSON number (not a boolean), finite, >= lo."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"{where} must be a number, got {_show(v)}")
        try:
            x = float(v)
        except OverflowError:
            self.fail(f"{where} is too large ({str(v)[:20]}...)")
        if not math.isfinite(x):
            self.fail(f"{where} must be finite, got {x}")
        if not x >= lo:
            self.fail(f"{where} must be >= {lo:g}, got {x!r}")
        return x

    def integer(self, v, where: str, lo: int = 0, hi: int | None = None) -> int:
        """A JSON integer (not a boolean) in [lo, hi)."""
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"{where} must be an integer, got {_show(v)}")
        if v < lo or (hi is not None and v >= hi):
            self.fail(f"{where} is {v}, out of range [{lo}, {hi if hi is not None else 'inf'})")
        return v

    def vector(self, v, n: int, where: str) -> list[float]:
        if not isinstance(v, list) or len(v) != n:
            self.fail(f"{where} must be a list of {n} numbers, got {_show(v)}")
        return [self.number(x, f"{where}[{i}]") for i, x in enumerate(v)]

    def text(self, v, where: str, optional: bool = True) -> str | None:
        if v is None and optional:
            return None
        if not isinstance(v, str):
            self.fail(f"{where} must be a string, got {_show(v)}")
        return v


def _show(v) -> str:
    """A short, one-line rendering of a JSON value for an error message."""
    t = json.dumps(v) if not isinstance(v, float) or math.isfinite(v) else repr(v)
    return t if len(t) <= 40 else t[:37] + "..."


def _read_source(r: _Reader, v) -> dict | None:
    """The ``source`` record (``map_record``), validated; None when absent."""
    if v is None:
        return None
    if not isinstance(v, dict):
        r.fail(f'"source" must be an object, got {_show(v)}')
    out = dict(v)
    for key in ("name", "partition", "layout", "negative", "radiance_blake2b"):
        r.text(v.get(key), f'"source.{key}"')
    if v.get("cells") is not None:
        r.integer(v["cells"], '"source.cells"', lo=1)
    if v.get("yaw") is not None:
        r.number(v["yaw"], '"source.yaw"')
    if v.get("to_world") is not None:
        m = v["to_world"]
        if not isinstance(m, list) or len(m) != 3:
            r.fail(f'"source.to_world" must be a 3x3 list of numbers, got {_show(m)}')
        out["to_world"] = [r.vector(row, 3, f'"source.to_world"[{i}]') for i, row in enumerate(m)]
    return out


def load_lights(path: str | Path, env=None) -> LightSet:
    """Read a lights.json; with ``env``, the selection is rebuilt against that map.

    Every malformed or inconsistent value is a DomegaError naming the file: not JSON, a missing
    or mistyped key, an empty light list, NaN or infinite numbers, a ``direction`` that is not a
    unit vector (or is zero), negative power where the recorded map cannot have it (only a map
    loaded with ``--negative keep`` has negative R^Delta; a box set from a file that does not
    record its map is given the benefit of the doubt), cell indices outside the map, region
    labels that do not cover the map. With ``env``, a different partition is an error and a map
    that differs otherwise (layout, yaw, --negative policy, content) a DomegaWarning
    (``check_map``); files without the ``source`` record load without one.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise DomegaError(f"{path}: no such file") from None
    except OSError as e:
        raise DomegaError(f"{path}: cannot read it ({e.strerror or type(e).__name__})") from None
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        msg = " ".join(str(e).split())[:200]
        raise DomegaError(f"{path}: not a domega lights.json ({type(e).__name__}: {msg})") from None
    try:
        return _parse_lights(_Reader(path), data, env)
    except RecursionError:
        raise DomegaError(f"{path}: not a domega lights.json (nested too deeply)") from None


def _parse_lights(r: _Reader, data, env) -> LightSet:
    path = r.path
    if not isinstance(data, dict):
        r.fail(f"not a domega lights.json (the top level must be an object, got {_show(data)})")
    if "lights" not in data:
        r.fail('not a domega lights.json (no "lights" list)')
    lights = data["lights"]
    if not isinstance(lights, list):
        r.fail(f'"lights" must be a list of lights, got {_show(lights)}')
    if not lights:
        r.fail('"lights" is empty: a light set needs at least one light (rebuild it with `domega lights`)')
    if data.get("count", len(lights)) != len(lights):
        r.fail(f"says count {_show(data.get('count'))} but holds {len(lights)} lights")
    kind = data.get("kind", "dirac")
    if kind not in ("dirac", "box"):
        r.fail(f'"kind" must be "dirac" or "box", got {_show(kind)}')
    method = r.text(data.get("method", "?"), '"method"', optional=False)
    partition = r.text(data.get("partition"), '"partition"')
    model = r.text(data.get("model", "box"), '"model"', optional=False)
    weights = data.get("weights")
    if weights is not None and weights not in WEIGHTS:
        r.fail(f'"weights" must be one of {", ".join(WEIGHTS)}, got {_show(weights)}')
    params = data.get("params", {})
    if not isinstance(params, dict):
        r.fail(f'"params" must be an object, got {_show(params)}')
    source = _read_source(r, data.get("source"))
    if env is not None and partition not in (None, env.partition.spec):
        r.fail(f"was built on {partition}, the map is {env.partition.spec}")
    k = env.partition.size if env is not None else (source or {}).get("cells")
    n = len(lights)

    d, p = np.empty((n, 3)), np.empty((n, 3))
    omega, spread, kappa = np.empty(n), np.empty(n), np.empty(n)
    cells, reps = [], []
    for i, light in enumerate(lights):
        at = f"light {i}"
        if not isinstance(light, dict):
            r.fail(f"{at} must be an object, got {_show(light)}")
        for key in ("direction", "power"):
            if key not in light:
                r.fail(f'{at} has no "{key}"')
        d[i] = r.vector(light["direction"], 3, f'{at}: "direction"')
        length = math.hypot(*d[i])  # no overflow for components near 1e308
        if length == 0.0:
            r.fail(f'{at}: "direction" is the zero vector; a light needs a unit direction towards it')
        if abs(length - 1.0) > DIRECTION_UNIT_ATOL:
            r.fail(f'{at}: "direction" {d[i].tolist()} has length {length:.9g}, not 1: directions must be unit '
                   "vectors (a longer one brightens the image by its length); normalize it")
        p[i] = r.vector(light["power"], 3, f'{at}: "power"')
        omega[i] = r.number(light.get("solid_angle", 0.0), f'{at}: "solid_angle"', lo=0.0)
        if omega[i] > 4.0 * np.pi * (1.0 + 1e-9):
            r.fail(f'{at}: "solid_angle" is {omega[i]!r} sr, more than the sphere\'s 4 pi')
        spread[i] = r.number(light.get("spread", 0.0), f'{at}: "spread"', lo=0.0)
        sharp = light.get("sharpness")
        kappa[i] = np.inf if sharp is None else r.number(sharp, f'{at}: "sharpness"', lo=0.0)
        if "cell" in light:
            cells.append(r.integer(light["cell"], f'{at}: "cell"', 0, k))
        if "representative_cell" in light:
            reps.append(r.integer(light["representative_cell"], f'{at}: "representative_cell"', 0, k))
        if light.get("cells") is not None:
            r.integer(light["cells"], f'{at}: "cells"', lo=0)
    if cells and len(cells) != n:
        r.fail(f'{len(cells)} of {n} lights carry "cell"; either every light has one or none')
    if reps and len(reps) != n:
        r.fail(f'{len(reps)} of {n} lights carry "representative_cell"; either every light has one or none')

    # Negative power: only R^Delta of a map loaded with --negative keep can be negative.
    recorded = (source or {}).get("negative")
    neg = np.flatnonzero((p < 0.0).any(axis=1))
    if neg.size and recorded != "keep" and (kind == "dirac" or source is not None):
        i = int(neg[0])
        why = (f"the map was loaded with --negative {recorded}" if recorded else
               "this file does not record a map loaded with --negative keep")
        r.fail(f'light {i}: "power" {p[i].tolist()} is negative, but {why}: a {kind} light\'s power is a sum of '
               "the map's R^Delta, which is >= 0 then; rebuild the lights with `domega lights`")

    with np.errstate(over="ignore"):
        total = p.sum(axis=0)
    if not np.isfinite(total).all():
        r.fail(f"the lights' powers sum to {total.tolist()}: too large for float64")
    env_power = total if data.get("env_power") is None else np.array(r.vector(data["env_power"], 3, '"env_power"'))
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # huge lobe values fail the checks, not NumPy
            lobes = _read_lobes(path, lights, p)
    except (ValueError, TypeError, OverflowError) as e:
        if isinstance(e, DomegaError):
            raise
        r.fail(f'malformed "lobes" ({type(e).__name__}: {" ".join(str(e).split())[:120]})')

    rle = data.get("labels_rle")
    if rle is not None:
        if not isinstance(rle, list) or len(rle) % 2:
            r.fail('"labels_rle" must be a list of [region, length, region, length, ...] integers')
        ints = [type(v) is int and -(1 << 62) < v < (1 << 62) for v in rle]
        runs = np.array([v if ok else 0 for v, ok in zip(rle, ints)], dtype=np.int64).reshape(-1, 2)
        bad = ~np.array(ints, dtype=bool).reshape(-1, 2) | (runs < [0, 1]) | (runs >= [n, 1 << 62])
        if bad.any():  # the first bad entry, with the message of a one-by-one check
            j = int(np.flatnonzero(bad.ravel())[0])
            if j % 2 == 0:
                r.integer(rle[j], f'"labels_rle"[{j}] (a region)', 0, n)
            r.integer(rle[j], f'"labels_rle"[{j}] (a run length)', 1, 1 << 62)

    sel = None
    if env is not None:
        if kind == "box" and rle is not None:
            if not reps:
                r.fail('a box set\'s lights need "representative_cell" (rebuild it with `domega lights`)')
            total = sum(rle[1::2])  # Python integers: no overflow
            if total != k:
                r.fail(f"region labels cover {total} cells, the map has {k}")
            sel = BoxSelection(k, n, labels=np.repeat(runs[:, 0], runs[:, 1]),
                               representative=np.array(reps, dtype=np.int64))
        elif kind == "dirac" and cells:
            sel = DiracSelection(k, n, cells=np.array(cells, dtype=np.int64))
    if sel is None:
        sel = DiracSelection(0, n, cells=np.zeros(n, dtype=np.int64))
    ls = LightSet(d, p, omega, spread, sel, method, partition or "?", model, env_power, params, sharpness=kappa,
                  lobes=lobes, weights=weights, source=source)
    if env is not None:
        check_map(ls, env, str(path))
    return ls
