"""The sphere and its partitions into cells omega_k with exact solid angles (seed Eqs. 4-7)."""

from .cubemap import Cubemap
from .frame import (
    angles_from_direction,
    check_rotation,
    direction_from_angles,
    normalize,
    rotation_yaw,
    uv_from_direction,
)
from .healpix import HEALPix
from .latlong import LatLong
from .partition import Partition

__all__ = [
    "Cubemap", "HEALPix", "LatLong", "Partition", "angles_from_direction", "check_rotation",
    "direction_from_angles", "normalize", "parse_partition", "rotation_yaw", "uv_from_direction",
]

_KINDS = {"latlong": LatLong.from_spec, "cubemap": lambda s: Cubemap(int(s)), "healpix": lambda s: HEALPix(int(s))}


def parse_partition(spec: str) -> Partition:
    """Build a partition from ``latlong:512x256``, ``cubemap:128`` or ``healpix:64``."""
    from ..errors import DomegaError

    kind, _, arg = spec.partition(":")
    if kind not in _KINDS or not arg:
        raise DomegaError(f"unknown partition {spec!r}; use latlong:WxH, cubemap:N or healpix:NSIDE")
    try:
        return _KINDS[kind](arg)
    except ValueError as e:
        raise DomegaError(f"bad partition {spec!r}: {e}") from None
