"""What a bake produces: arrays in domega's world frame, independent of any file format.

A :class:`Bake` is produced by the prefilter (the numbers) and consumed by the writers (the
bytes); neither side needs the other's internals. Cube faces are in the KTX/Vulkan order
(+X, -X, +Y, -Y, +Z, -Z), row 0 at the top, with the directions of CONV-KTXCUBE in
docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Sun:
    """The dominant compact source, cut out of the map into a directional light.

    ``direction`` points from the scene towards the sun (unit, world frame). ``irradiance`` is
    the RGB irradiance in W m^-2 on a surface facing the sun (the sum of R^Delta over the cut
    cells); ``illuminance`` the same in lux through the photopic weights. ``angular_diameter`` is
    in degrees, fitted to the cut region; ``cells`` the number of map cells cut out.
    """

    direction: np.ndarray
    irradiance: np.ndarray
    illuminance: float
    angular_diameter: float
    cells: int


@dataclass(frozen=True, eq=False)
class Bake:
    """An engine bake of one environment map.

    - ``specular[k]``: mip k of the prefiltered specular cubemap, (6, N_k, N_k, 3) float32 with
      N_k = size >> k, KTX face order; ``roughness[k]`` the perceptual roughness of mip k under
      ``roughness_map`` (GGX alpha = roughness^2).
    - ``irradiance``: the irradiance cubemap, (6, M, M, 3) float32, by the exact Lambert sum.
    - ``sh``: ((order + 1)^2, 3) SH coefficients of the irradiance in domega's basis order and
      normalization (CONV-SH); ``sh_conventions`` the same coefficients in other engines'
      conventions, by name (e.g. ``"threejs"``, ``"filament"``).
    - ``lut``: the DFG LUT, (S, S, 4) float32: channels 0, 1 the single-scatter scale and bias,
      2, 3 the multiscatter ones; rows are roughness, columns n.v (CONV-DFG).
    - ``sun``: the cut-out sun, or None (``--sun none``).
    - ``meta``: provenance and units (map, layout, yaw, reading, policies, BRDF, bounds,
      timings), written as-is into ibl.json.
    """

    specular: list
    roughness: np.ndarray
    roughness_map: str
    irradiance: np.ndarray
    sh: np.ndarray
    sh_conventions: dict
    lut: np.ndarray
    sun: Sun | None = None
    meta: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        return int(self.specular[0].shape[1])

    @property
    def mips(self) -> int:
        return len(self.specular)
