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
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..environment import LUMINANCE_WEIGHTS
from ..errors import DomegaError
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

    def __post_init__(self):
        if self.sharpness is None:
            object.__setattr__(self, "sharpness", np.full(len(self.directions), np.inf))

    @property
    def count(self) -> int:
        return len(self.directions)

    @property
    def total_power(self) -> np.ndarray:
        return self.power.sum(axis=0)

    def to_dict(self) -> dict:
        sel = self.selection
        lights = []
        for i in range(self.count):
            d = {
                "direction": [float(v) for v in self.directions[i]],
                "power": [float(v) for v in self.power[i]],
                "solid_angle": float(self.solid_angle[i]),
                "spread": float(self.spread[i]),
                "sharpness": float(self.sharpness[i]) if np.isfinite(self.sharpness[i]) else None,
            }
            if sel.kind == "dirac":
                d["cell"] = int(sel.cells[i])
            else:
                d["representative_cell"] = int(sel.representative[i])
                d["cells"] = int(np.count_nonzero(sel.labels == i)) if self.count <= 4096 else None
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
        if sel.kind == "box":
            out["labels_rle"] = _rle(sel.labels)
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


def _rle(labels: np.ndarray) -> list[int]:
    """Run-length encoding [value, length, value, length, ...] of per-cell region labels."""
    labels = np.asarray(labels)
    if labels.size == 0:
        return []
    change = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [labels.size]]))
    return np.stack([labels[starts], lengths], axis=1).ravel().astype(int).tolist()


def _unrle(rle: list[int], size: int) -> np.ndarray:
    a = np.asarray(rle, dtype=np.int64).reshape(-1, 2)
    out = np.repeat(a[:, 0], a[:, 1])
    if out.size != size:
        raise DomegaError(f"lights.json region labels cover {out.size} cells, the map has {size}")
    return out


def region_lights(labels: np.ndarray, count: int, env, method: str, model: str = "box",
                  power_irradiance: np.ndarray | None = None, params: dict | None = None) -> LightSet:
    """A box light set from per-cell region labels (every region must hold a cell).

    direction = energy centroid (luminance of R^Delta) of the region, or its solid-angle
    centroid if it has no energy; power = sum R^Delta (or ``power_irradiance`` when a method
    deliberately uses other weights); spread = energy-weighted RMS angle to the direction.
    """
    from ._stats import region_spread, region_stats

    labels = np.ascontiguousarray(labels, dtype=np.int64)
    k = env.partition.size
    if labels.shape != (k,) or (k and (labels.min() < 0 or labels.max() >= count)):
        raise DomegaError(f"{method}: region labels must be {k} integers in [0, {count})")
    d = np.ascontiguousarray(env.directions)
    sa = np.ascontiguousarray(env.partition.solid_angles)
    e = np.ascontiguousarray(env.irradiance if power_irradiance is None else power_irradiance)
    lum = np.maximum(e @ LUMINANCE_WEIGHTS, 0.0)
    n, power, omega, c, wsum, lum_sum, first = region_stats(labels, d, e, lum, sa, count)
    if np.any(n == 0):
        raise DomegaError(f"{method}: produced {int(np.count_nonzero(n))} non-empty regions, {count} were asked")
    norm = np.linalg.norm(c, axis=1)
    # vMF fit by moments: mean resultant length rbar, kappa ~ rbar (3 - rbar^2) / (1 - rbar^2)
    # (Banerjee et al. 2005, "Clustering on the Unit Hypersphere using von Mises-Fisher Distributions").
    rbar = np.clip(norm / wsum, 0.0, 1.0)
    with np.errstate(divide="ignore"):
        kappa = np.where(rbar < 1.0 - 1e-13, rbar * (3.0 - rbar * rbar) / (1.0 - rbar * rbar), np.inf)
    # A region symmetric about the origin has no centroid direction: use its first cell's.
    c = np.where(norm[:, None] > 1e-12, c / np.maximum(norm, 1e-300)[:, None], d[first])
    s2, rep = region_spread(labels, d, lum, sa, lum_sum, np.ascontiguousarray(c), count)
    spread = np.sqrt(s2 / wsum)
    spread[n == 1] = 0.0  # a single cell is a point: no rounding noise
    # rep: the region's cell nearest the light direction, for Eq. 18's S_delta.
    sel = BoxSelection(k, count, labels=labels, representative=rep)
    lobes = _region_lobes(labels, d, e, lum, sa, lum_sum, omega, np.ascontiguousarray(c), count)
    return LightSet(c, power, omega, spread, sel, method, env.partition.spec, model, env.power.copy(), params or {},
                    sharpness=kappa, lobes=lobes)


def _region_lobes(labels, d, e, lum, sa, lum_sum, omega, light_dir, count) -> Lobes:
    """Each region's energy as up to four Gaussian lobes fitted by moments (CONV-LOBES)."""
    from ._stats import lobe_moments

    n, power, z, tangent, sigma = lobe_moments(labels, d, e, lum, sa, lum_sum, omega, light_dir, count, LOBE_SPLIT)
    keep = n > 0
    return Lobes(np.flatnonzero(keep) // 4, z[keep], tangent[keep], sigma[keep], power[keep])


def dirac_lights(cells: np.ndarray, env, method: str, weights: np.ndarray | None = None,
                 params: dict | None = None) -> LightSet:
    """A Dirac light set: light l samples cell ``cells[l]`` (seed Eq. 14), power R^Delta_k w_l."""
    cells = np.asarray(cells, dtype=np.int64)
    w = np.ones(len(cells)) if weights is None else np.asarray(weights, dtype=np.float64)
    power = env.irradiance[cells] * w[:, None]  # seed Eq. 16: the reduced lighting R^Delta S
    sel = DiracSelection(env.partition.size, len(cells), cells=cells, weights=None if weights is None else w)
    return LightSet(env.directions[cells].copy(), power, env.partition.solid_angles[cells].copy(),
                    np.zeros(len(cells)), sel, method, env.partition.spec, "box", env.power.copy(), params or {})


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


def load_lights(path: str | Path, env=None) -> LightSet:
    """Read a lights.json; with ``env``, the selection is rebuilt against that map."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        lights = data["lights"]
        d = np.array([l_["direction"] for l_ in lights], dtype=np.float64).reshape(-1, 3)
        p = np.array([l_["power"] for l_ in lights], dtype=np.float64).reshape(-1, 3)
        omega = np.array([l_.get("solid_angle", 0.0) for l_ in lights], dtype=np.float64)
        spread = np.array([l_.get("spread", 0.0) for l_ in lights], dtype=np.float64)
        kappa = np.array([np.inf if l_.get("sharpness") is None else l_["sharpness"] for l_ in lights], dtype=np.float64)
        lobes = _read_lobes(path, lights, p)
    except FileNotFoundError:
        raise DomegaError(f"{path}: no such file") from None
    except DomegaError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DomegaError(f"{path}: not a domega lights.json ({type(e).__name__}: {e})") from None
    if data.get("count", len(lights)) != len(lights):
        raise DomegaError(f"{path}: says count {data.get('count')} but holds {len(lights)} lights")
    kind = data.get("kind", "dirac")
    sel = None
    if env is not None:
        if data.get("partition") not in (None, env.partition.spec):
            raise DomegaError(f"{path}: was built on {data.get('partition')}, the map is {env.partition.spec}")
        k = env.partition.size
        if kind == "box" and "labels_rle" in data:
            labels = _unrle(data["labels_rle"], k)
            rep = np.array([l_["representative_cell"] for l_ in lights], dtype=np.int64)
            sel = BoxSelection(k, len(lights), labels=labels, representative=rep)
        elif kind == "dirac" and all("cell" in l_ for l_ in lights):
            sel = DiracSelection(k, len(lights), cells=np.array([l_["cell"] for l_ in lights], dtype=np.int64))
    if sel is None:
        sel = DiracSelection(0, len(lights), cells=np.zeros(len(lights), dtype=np.int64))
    return LightSet(d, p, omega, spread, sel, data.get("method", "?"), data.get("partition", "?"),
                    data.get("model", "box"), np.asarray(data.get("env_power", p.sum(axis=0)), dtype=np.float64),
                    data.get("params", {}), sharpness=kappa, lobes=lobes)
