"""A light set read through a reading of its map (:func:`domega.environment.read`; CONV-READING).

A light set is a selection over the map's cells (seed Sec. 3); its values come from a reading.
Built on the box reading, a set is read under another one (the bilinear reading, or sub-cells)
by grouping the reading's points by the cell their centre lies in: every point belongs to one
cell, so it carries that cell's region label (box sets) or its light (Dirac sets).

* A box set becomes a set over the reading's points: its regions are the same cells, their
  power is the sum of R^Delta of their points (seed Eq. 12 under the reading), and the energy
  centroid, spread, vMF sharpness, lobes and Eq. 18's representative are fitted to those points
  by :func:`~.lightset.region_lights`, as for a set built on the reading's own map.
  ``median_cut_unweighted`` keeps its deliberate error: each point's power is R_m 4 pi / M.
  Dirac lights with ``--weights voronoi`` (a box selection of their Voronoi regions) take their
  regions' power under the reading and stay points at their own directions.
* A Dirac light samples its cell (seed Eq. 14): its power is that cell's R^Delta under the reading
  times the light's weight; its direction stays the cell's centre.

A set built on the reading's own map (``domega.build_lights(env, ..., model=...)``: its cells are
the reading's points, so L can reach their number M and each estimator is exact where it is
for a box map) is returned as it is, and so is any set under the identity reading (box, one point
per cell).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import DomegaError


def read_lights(lights, reading):
    """``lights`` (built on ``reading.source``'s cells) under ``reading`` (module docstring); the
    result is kept while ``lights`` lives, for the same reading."""
    kept = lights.__dict__.setdefault("_read_under", [])  # lives and dies with lights
    for r, out in kept:
        if r is reading:
            return out
    out = _read_lights(lights, reading)
    if out is not lights:
        kept.append((reading, out))
    return out


def _read_lights(lights, reading):
    sel = lights.selection
    if reading.identity or (sel.size == reading.map.partition.size and lights.partition == reading.map.partition.spec
                            and lights.model == reading.model):
        return lights
    k = reading.source.partition.size
    if sel.size != k or lights.partition not in (reading.source.partition.spec, "?"):
        raise DomegaError(f"--model {reading.model} reads a light set through its cells, but this light set "
                          f"({lights.method}, built on {lights.partition}) carries no cells of the map "
                          f"{reading.source.partition.spec}; rebuild it with `domega lights` on this map, "
                          "or use --model box")
    if sel.kind == "box":
        from .lightset import region_lights

        labels = np.asarray(sel.labels, dtype=np.int64)[reading.cells]
        power = None
        if lights.params.get("weighting") == "none":  # the common error, kept: R 4 pi / M (seed Eq. 3)
            power = np.multiply(reading.map.radiance, 4.0 * np.pi / reading.map.partition.size, dtype=np.float64)
        out = region_lights(labels, lights.count, reading.map, lights.method, model=reading.model,
                            power_irradiance=power, params=lights.params)
        if lights.weights != "voronoi":
            return out
        # Point lights carrying their Voronoi regions' power (--weights voronoi) stay points at their
        # own directions; Eq. 18 samples, per region, the reading's point nearest the light.
        near = np.einsum("kc,kc->k", reading.map.directions, lights.directions[labels])
        order = np.lexsort((-near, labels))
        first = np.r_[True, labels[order][1:] != labels[order][:-1]]
        rep = np.asarray(out.selection.representative, dtype=np.int64).copy()
        rep[labels[order][first]] = order[first]
        return dataclasses.replace(out, directions=lights.directions, sharpness=lights.sharpness, lobes=None,
                                   weights="voronoi", spread=lights.spread,
                                   selection=dataclasses.replace(out.selection, representative=rep))
    w = np.ones(lights.count) if getattr(sel, "weights", None) is None else np.asarray(sel.weights, dtype=np.float64)
    power = reading.cell_irradiance[np.asarray(sel.cells, dtype=np.int64)] * w[:, None]  # seed Eq. 16 under the reading
    return dataclasses.replace(lights, power=power, model=reading.model)
