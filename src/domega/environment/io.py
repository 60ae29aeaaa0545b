"""Reading and writing HDR images, and loading environment maps from files.

All pixel I/O goes through OpenImageIO (the VFX-standard image library): it reads OpenEXR with
every compression (DWAA/DWAB, PIZ, ZIP, half and float), Radiance RGBE ``.hdr`` and PFM, and
writes EXR and PNG. This module does no numerics beyond the tone map for PNG previews; it turns
library failures into one-line :class:`DomegaError` messages that name the file.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from ..errors import DomegaError, DomegaWarning
from ..files import atomic_write
from ..limits import refuse_over_memory
from ..sphere import Cubemap, LatLong
from ..sphere.cubemap import FACE_FILE_TAGS
from .envmap import EnvironmentMap, has_power, no_power_message
from .layout import LAYOUTS, check_layout, detect_layout, faces_from_cross
from .policies import (NEGATIVE_POLICIES, NONFINITE_POLICIES, apply_negative, apply_nonfinite, cell_power,
                       known_power, negative_statistics)


#: Peak bytes per map cell while a map loads: the float32 pixels (12), which are the map's radiance,
#: the solid angles (8) and the policies' work (the non-finite check's masks; ``absorb`` searches
#: only near the negative cells of a lat-long map); measured 20 on a 4096x2048 lat-long map (peak RSS
#: of ``load_environment`` less an idle process's; 56 with the float64 radiance of before, 200 before
#: issue 13); a cross-layout cube map adds its float32 copy of the faces (12). The refusal before
#: reading uses it.
LOAD_BYTES_PER_CELL = 32
#: the PNG preview's exposure range in stops (2^64 ~ 1.8e19 already maps any float32 pixel to 0 or 1)
MAX_EXPOSURE = 64


def check_memory(path: str, width: int, height: int, bytes_per_cell: int = LOAD_BYTES_PER_CELL) -> None:
    """Refuse, before allocating, a map whose load would need more memory than the system has."""
    refuse_over_memory(int(width) * int(height) * bytes_per_cell, f"{path}: a {width}x{height} map", " to load",
                       "use a smaller map (resize it) or a machine with more memory")


def _oiio_error(getter) -> str:
    """The last line of an OpenImageIO error message, even when it is not valid UTF-8."""
    try:
        lines = getter().strip().splitlines()
    except UnicodeDecodeError:  # a corrupt header attribute name quoted in the message
        return "a header attribute is not valid text"
    return lines[-1] if lines else ""


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Float32 RGB pixels (H, W, 3) of an image file; grey images are repeated to RGB.

    Every failure of the file (missing, empty, corrupt, truncated, a header that declares more
    pixels than memory holds) is a DomegaError naming it.
    """
    path = str(path)
    if not os.path.exists(path):
        raise DomegaError(f"{path}: no such file")
    if os.path.isdir(path):
        raise DomegaError(f"{path}: is a directory, not an image")
    if os.path.getsize(path) == 0:
        raise DomegaError(f"{path}: the file is empty (0 bytes)")
    try:
        return _read_pixels(path)
    except DomegaError:
        raise
    except MemoryError:
        raise DomegaError(f"{path}: out of memory while reading the image; use a smaller map") from None
    except Exception as exc:  # the reader's own failure on a malformed file: name the file, no traceback
        raise DomegaError(f"{path}: not a readable image ({type(exc).__name__}: {exc})") from None


def _read_pixels(path: str) -> np.ndarray:
    # PFM stores rows bottom to top; OIIO 3.2 flips them to top-first only when opened with a config.
    config = oiio.ImageSpec()
    config.attribute("pnm:pfmflip", 1)
    inp = oiio.ImageInput.open(path, config)
    if inp is None:
        raise DomegaError(f"{path}: not a readable image ({_oiio_error(oiio.geterror) or 'unknown format'})")
    try:
        spec = inp.spec()
        if spec.width <= 0 or spec.height <= 0 or spec.nchannels <= 0:
            raise DomegaError(f"{path}: the image is empty ({spec.width}x{spec.height})")
        check_memory(path, spec.width, spec.height)
        warn_ldr(path, inp.format_name(), spec.format)
        nch = min(spec.nchannels, 3)
        pixels = inp.read_image(0, 0, 0, nch, oiio.FLOAT)
        if pixels is None:
            raise DomegaError(f"{path}: the file is truncated or corrupt ({_oiio_error(inp.geterror) or 'read failed'})")
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, nch)
    if nch == 1:
        pixels = np.repeat(pixels, 3, axis=2)
    elif nch == 2:
        raise DomegaError(f"{path}: has 2 channels; domega needs RGB or grey")
    return pixels


#: pixel types of high-dynamic-range files (OpenEXR half/float, RGBE and PFM read as float)
_HDR_TYPES = (oiio.HALF, oiio.FLOAT, oiio.DOUBLE)


def warn_ldr(path: str, format_name: str, pixel_type) -> bool:
    """Warn (DomegaWarning) if a file stores integer pixels (PNG, JPEG, 8/16-bit TIFF): LDR,
    display-referred values that domega reads as linear radiance; True if it warned."""
    if pixel_type.basetype in _HDR_TYPES:
        return False
    bits = 8 * pixel_type.size()
    warnings.warn(f"{path}: a {format_name.upper()} image of {bits}-bit pixels is LDR (low dynamic range, display-referred, "
                  "usually sRGB-encoded and clipped at 1): its values are taken as linear radiance in [0, 1], so "
                  "the lighting's power and contrast are wrong; use an HDR map (OpenEXR .exr, Radiance .hdr or "
                  ".pfm)", DomegaWarning, stacklevel=4)
    return True


def _write(path: str, pixels: np.ndarray, fmt, attrs: dict) -> None:
    h, w = pixels.shape[:2]
    c = 1 if pixels.ndim == 2 else pixels.shape[2]
    spec = oiio.ImageSpec(w, h, c, fmt)
    for k, v in attrs.items():
        spec.attribute(k, v)
    out = oiio.ImageOutput.create(path)
    if out is None or not out.open(path, spec):
        raise DomegaError(f"{path}: cannot write ({oiio.geterror().strip()})")
    ok = out.write_image(np.ascontiguousarray(pixels))
    out.close()
    if not ok:
        raise DomegaError(f"{path}: cannot write ({out.geterror().strip()})")


def write_exr(path: str | os.PathLike, pixels: np.ndarray, half: bool = False) -> Path:
    """Write linear float pixels (H, W[, C]) to an OpenEXR file (ZIP compression)."""
    arr = np.asarray(pixels, dtype=np.float32)
    return atomic_write(path, lambda tmp: _write(tmp, arr, oiio.HALF if half else oiio.FLOAT, {"compression": "zip"}))


def write_exr_channels(path: str | os.PathLike, channels: dict[str, np.ndarray]) -> Path:
    """Write named float channels to one OpenEXR file (ZIP), e.g. ``{"R": .., "G": .., "B": ..,
    "normal.X": .., "depth": ..}``, each (H, W); the names are the file's channel names, in order."""
    names = list(channels)
    planes = [np.asarray(channels[n], dtype=np.float32) for n in names]
    if not planes or any(p.ndim != 2 or p.shape != planes[0].shape for p in planes):
        raise DomegaError("write_exr_channels needs one or more (H, W) planes of one shape")
    arr = np.ascontiguousarray(np.stack(planes, axis=-1))

    def write(tmp):
        h, w, c = arr.shape
        spec = oiio.ImageSpec(w, h, c, oiio.FLOAT)
        spec.channelnames = tuple(names)
        spec.attribute("compression", "zip")
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise DomegaError(f"{path}: cannot write ({oiio.geterror().strip()})")
        ok = out.write_image(arr)
        out.close()
        if not ok:
            raise DomegaError(f"{path}: cannot write ({out.geterror().strip()})")

    return atomic_write(path, write)


def check_exposure(exposure, flag: str = "--exposure") -> float:
    """``exposure`` (stops) as a finite float, or a DomegaError naming ``flag``."""
    try:
        value = float(exposure)
    except (TypeError, ValueError):
        raise DomegaError(f"{flag} must be a number of stops, got {exposure!r}") from None
    if not np.isfinite(value) or abs(value) > MAX_EXPOSURE:
        raise DomegaError(f"{flag} must be a finite number of stops between -{MAX_EXPOSURE} and {MAX_EXPOSURE}, "
                          f"got {exposure!r}; e.g. {flag} 0 or {flag} -2")
    return value


def tonemap(pixels: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """8-bit sRGB of linear pixels: scale by 2^exposure, clip to [0, 1], sRGB transfer curve."""
    exposure = check_exposure(exposure)
    x = np.clip(np.nan_to_num(np.asarray(pixels, dtype=np.float64)) * 2.0 ** exposure, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def write_png(path: str | os.PathLike, pixels: np.ndarray, exposure: float = 0.0) -> Path:
    """Write a tone-mapped 8-bit sRGB PNG preview of linear pixels."""
    arr = tonemap(pixels, exposure)
    return atomic_write(path, lambda tmp: _write(tmp, arr, oiio.UINT8, {}))


def check_yaw(yaw, flag: str = "--yaw") -> float:
    """``yaw`` (degrees) as a finite float, or a DomegaError naming ``flag``."""
    try:
        value = float(yaw)
    except (TypeError, ValueError):
        raise DomegaError(f"{flag} must be a number of degrees, got {yaw!r}") from None
    if not np.isfinite(value):
        raise DomegaError(f"{flag} must be a finite number of degrees, got {yaw!r}; e.g. {flag} 90")
    return value


def load_environment(path: str | os.PathLike, layout: str = "auto", negative: str = "absorb",
                     nonfinite: str = "error", warn: bool = True, yaw: float = 0.0) -> EnvironmentMap:
    """Load an environment map from a file (or six face files, a path with ``{face}``).

    ``layout`` is one of ``auto``, ``latlong``, ``cross-h``, ``cross-v``, ``faces``; the
    negative and non-finite policies are those of :mod:`domega.environment.policies`; ``yaw``
    turns the map about +Y by that many degrees (``--yaw``). A map with no power (every pixel 0
    after the policies) loads, with a warning (``warn``). The map keeps the file's float32 pixels
    as its radiance (no float64 copy; the policies work in place).
    """
    path = str(path)
    yaw = check_yaw(yaw)  # before the file is read
    raw = read_cells(path, layout, nonfinite)
    return finish_environment(raw, negative, warn, yaw)


@dataclass
class RawCells:
    """A map as read, before the negative policy: its partition, its float32 radiance (K, 3),
    writeable and owned, and the report so far (:func:`read_cells`)."""

    path: str
    partition: object
    radiance: np.ndarray
    layout: str
    report: dict
    #: ``policies.negative_statistics`` of ``radiance`` when the read took them in its non-finite check's
    #: pass (a lat-long map with no NaN or Inf), else None
    statistics: object = None


def read_cells(path: str, layout: str = "auto", nonfinite: str = "error") -> RawCells:
    """Read a map's pixels into per-cell float32 radiance, with the non-finite policy applied."""
    path = str(path)
    if layout not in LAYOUTS:
        raise DomegaError(f"unknown --layout {layout!r}; use one of {', '.join(LAYOUTS)}")
    if layout == "faces" or (layout == "auto" and "{face}" in path):
        if "{face}" not in path:
            raise DomegaError(f"{path}: --layout faces needs a path with {{face}}, e.g. env_{{face}}.exr")
        faces, nonfinite_pixels = [], 0
        for tag in FACE_FILE_TAGS:
            name = path.replace("{face}", tag)
            img = read_image(name)
            if img.shape[0] != img.shape[1] or (faces and img.shape != faces[0].shape):
                raise DomegaError(f"{name}: cube faces must be square and all the same size, got {img.shape[1]}x{img.shape[0]}")
            img, rep = apply_nonfinite(img, nonfinite, name)
            faces.append(img)
            nonfinite_pixels += rep["nonfinite_pixels"]  # counted before --nonfinite zero clears them
        cells = np.stack(faces)
        del faces, img
        partition, layout, report = Cubemap(cells.shape[1]), "faces", {**rep, "nonfinite_pixels": nonfinite_pixels}
        statistics = None
    else:
        img = read_image(path)
        h, w = img.shape[:2]
        if layout == "auto":
            layout = detect_layout(w, h, path)
        check_layout(layout, w, h, path)
        statistics = None
        if layout == "latlong" and nonfinite in NONFINITE_POLICIES and img.dtype == np.float32 \
                and img.flags.c_contiguous and img.shape[2] == 3:
            # One pass over the pixels: the non-finite check and the negative policy's statistics
            # (and the power), for a map without NaN or Inf; with some, the non-finite policy as below.
            partition = LatLong(w, h)
            statistics = negative_statistics(img.reshape(-1, 3), None, partition)
            if statistics.nonfinite_pixels:
                statistics = None
            else:
                report = {"nonfinite_pixels": 0, "nonfinite_policy": nonfinite}
        if statistics is None:
            img, report = apply_nonfinite(img, nonfinite, path)
        if layout == "latlong":
            partition, cells = (partition if statistics is not None else LatLong(w, h)), img
        else:
            cells = faces_from_cross(img, layout)
            partition = Cubemap(cells.shape[1])
        del img
    # The file's float32 pixels are the map's radiance: a view of them when they are laid out in
    # cell order already (lat-long), else one float32 copy.
    # ``cells`` is this function's own buffer (or a view of the reader's, which nothing else holds).
    owner = cells if cells.base is None else cells.base
    radiance = np.ascontiguousarray(partition.from_image(cells), dtype=np.float32)
    if not radiance.flags.writeable or not radiance.flags.owndata and radiance.base is not owner \
            and radiance.base is not cells:
        radiance = radiance.copy()
    del cells
    return RawCells(path, partition, radiance, layout, report, statistics)


def finish_environment(raw: RawCells, negative: str = "absorb", warn: bool = True, yaw: float = 0.0,
                       applied: tuple[np.ndarray, dict] | None = None, statistics=None) -> EnvironmentMap:
    """The map of ``raw`` under the ``negative`` policy (applied in place: ``raw.radiance`` becomes
    the map's read-only radiance, so ``raw`` is used up), turned by ``yaw`` degrees. ``applied``:
    (radiance, report) of that policy when the caller has applied it already (``domega info``), and
    ``statistics`` the ``policies.negative_statistics`` of ``raw.radiance`` it took. The map's power is
    summed here, once (from that pass when the policy left the sums valid, ``policies.known_power``;
    the bits of ``EnvironmentMap.power``)."""
    path, partition = raw.path, raw.partition
    try:
        if applied is None:
            if statistics is None:
                statistics = raw.statistics
            if statistics is None and negative in NEGATIVE_POLICIES:
                statistics = negative_statistics(raw.radiance, None, partition)  # one pass: also the power
            radiance, neg_report = apply_negative(raw.radiance, None, negative, path, warn=warn, partition=partition,
                                                  inplace=True, statistics=statistics)
        else:
            radiance, neg_report = applied
    except MemoryError:
        raise DomegaError(f"{path}: out of memory loading a map of {partition.size} cells ({partition.spec}); "
                          f"it needs about {partition.size * LOAD_BYTES_PER_CELL / 2**30:.1f} GiB") from None
    raw.radiance = None
    radiance.setflags(write=False)  # EnvironmentMap takes a read-only float32 or float64 array as it is
    report = {**raw.report, **neg_report, "layout": raw.layout, "file": path}
    env = EnvironmentMap(partition, radiance, name=Path(path).stem.replace("{face}", ""), report=report)
    power = _map_power(env, statistics, negative)
    if warn:
        warn_no_power(env, path)
    if yaw:
        from ..sphere import rotation_yaw

        env = env.rotated(rotation_yaw(yaw))
        _map_power(env, None, negative, power)
    return env


def _map_power(env: EnvironmentMap, statistics, negative: str, power: np.ndarray | None = None) -> np.ndarray:
    """``env.power`` set once for a freshly loaded map (the cached value ``EnvironmentMap.power`` would
    compute: its radiance times the cells' solid angles, summed cell by cell in index order): ``power``
    or the statistics pass's sums where they are valid, else one pass that reads a lat-long map's solid
    angles from its rows (``policies.cell_power``) instead of the (K,) float64 array."""
    if "power" not in env.__dict__:
        if power is None:
            power = known_power(statistics, negative)
        if power is None:
            power = cell_power(env.radiance, None, env.partition)
        power = np.array(power, dtype=np.float64)
        power.setflags(write=False)
        env.__dict__["power"] = power  # as cached_property stores it (the class is frozen)
    return env.__dict__["power"]


def warn_no_power(env: EnvironmentMap, source: str) -> bool:
    """Warn (DomegaWarning) if the map has no power; True if it has none."""
    if has_power(env):
        return False
    warnings.warn(no_power_message(env, source) + ": renders under it are black and its lights carry no power; "
                  "check the file, its exposure and --negative", DomegaWarning, stacklevel=3)
    return True


def save_environment(path: str | os.PathLike, env: EnvironmentMap) -> Path:
    """Write a map in its partition's natural layout: lat-long EXR, or a horizontal cross."""
    from .layout import cross_from_faces

    if isinstance(env.partition, LatLong):
        return write_exr(path, env.image)
    if isinstance(env.partition, Cubemap):
        return write_exr(path, cross_from_faces(env.image, "cross-h"))
    raise DomegaError(f"{env.partition.spec} has no image layout to save; resample it to latlong or cubemap first")
