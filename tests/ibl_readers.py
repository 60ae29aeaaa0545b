"""Independent readers of the bake's files, written from the specifications, not from domega's writers,
and a synthetic :class:`~domega.engine.types.Bake` to write.

* :func:`read_ktx2`: KTX 2.0 (Khronos KTX 2.0 specification, Secs. 3.1-3.10; Data Format
  Specification 1.3, basic descriptor block), checking what ``ktx validate`` checks of a file
  without supercompression: identifier, header fields, the level index (offsets aligned to
  lcm(texel size, 4), levels stored smallest first, byte lengths of whole levels), DFD sizes and
  samples, key/value entries sorted by key;
* :func:`read_dds`: DDS with the DX10 header (Microsoft's DDS_HEADER, DDS_PIXELFORMAT,
  DDS_HEADER_DXT10 pages), checking sizes, flags and the data length.
"""

from __future__ import annotations

import math
import struct

import numpy as np

KTX2_ID = bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
#: vkFormat -> (bytes per component, NumPy dtype) for the formats domega writes
VK = {97: (2, "<f2"), 109: (4, "<f4")}


def read_ktx2(data: bytes) -> dict:
    """Parse a KTX2 file; a dict of its header, DFD, key/values and levels (arrays, level 0 first)."""
    assert data[:12] == KTX2_ID, "not a KTX2 identifier"
    (vk, type_size, width, height, depth, layers, faces, level_count, scheme) = struct.unpack_from("<9I", data, 12)
    dfd_off, dfd_len, kvd_off, kvd_len = struct.unpack_from("<4I", data, 48)
    sgd_off, sgd_len = struct.unpack_from("<2Q", data, 64)
    assert vk in VK and VK[vk][0] == type_size, (vk, type_size)
    assert scheme == 0 and sgd_off == 0 and sgd_len == 0
    assert depth == 0 and layers == 0 and faces in (1, 6) and level_count >= 1
    if faces == 6:
        assert width == height, "cube faces must be square"
    texel = 4 * type_size
    align = texel * 4 // math.gcd(texel, 4)
    levels, previous_offset = [], None
    for k in range(level_count):
        off, length, ulength = struct.unpack_from("<3Q", data, 80 + 24 * k)
        w, h = max(1, width >> k), max(1, height >> k)
        assert length == ulength == faces * w * h * texel, f"level {k}: length {length}"
        assert off % align == 0, f"level {k} at {off} is not aligned to {align}"
        assert off + length <= len(data)
        if previous_offset is not None:
            assert off < previous_offset, "levels must be stored smallest first"
        previous_offset = off
        a = np.frombuffer(data, dtype=VK[vk][1], count=faces * w * h * 4, offset=off)
        levels.append(a.reshape((faces, h, w, 4) if faces == 6 else (h, w, 4)).astype(np.float32))
    # Data format descriptor: total size, then one basic block (DF spec Sec. 5)
    total = struct.unpack_from("<I", data, dfd_off)[0]
    assert total == dfd_len
    word0, version, block_size = struct.unpack_from("<IHH", data, dfd_off + 4)
    assert word0 == 0 and version == 2 and block_size == dfd_len - 4
    model, primaries, transfer, flags = data[dfd_off + 12:dfd_off + 16]
    bytes_plane0 = data[dfd_off + 20]
    n_samples = (block_size - 24) // 16
    samples = []
    for i in range(n_samples):
        bit_offset, bit_length, channel_type = struct.unpack_from("<HBB", data, dfd_off + 28 + 16 * i)
        lower, upper = struct.unpack_from("<II", data, dfd_off + 28 + 16 * i + 8)
        samples.append({"bit_offset": bit_offset, "bits": bit_length + 1, "channel": channel_type & 0x0F,
                        "float": bool(channel_type & 0x80), "signed": bool(channel_type & 0x40),
                        "lower": struct.unpack("<f", struct.pack("<I", lower))[0],
                        "upper": struct.unpack("<f", struct.pack("<I", upper))[0]})
    # Key/value data: length-prefixed "key\0value", each padded to 4 bytes, sorted by key
    kvd, p = {}, kvd_off
    while p < kvd_off + kvd_len:
        n = struct.unpack_from("<I", data, p)[0]
        entry = data[p + 4:p + 4 + n]
        key, _, value = entry.partition(b"\x00")
        kvd[key.decode()] = value
        p += 4 + n + (-n % 4)
    assert list(kvd) == sorted(kvd)
    assert dfd_off >= 80 + 24 * level_count and kvd_off >= dfd_off + dfd_len
    return {"vkFormat": vk, "typeSize": type_size, "width": width, "height": height, "faces": faces,
            "levels": levels, "dfd": {"model": model, "primaries": primaries, "transfer": transfer, "flags": flags,
                                      "bytes_plane0": bytes_plane0, "samples": samples}, "kvd": kvd}


DXGI = {10: "<f2", 2: "<f4"}


def read_dds(data: bytes) -> dict:
    """Parse a DDS file with the DX10 header; its fields and the levels, per face (level 0 first)."""
    assert data[:4] == b"DDS "
    size, flags, height, width, pitch, depth, mips = struct.unpack_from("<7I", data, 4)
    assert size == 124
    pf_size, pf_flags, fourcc = struct.unpack_from("<II4s", data, 4 + 72)
    assert pf_size == 32 and pf_flags & 0x4 and fourcc == b"DX10"
    caps, caps2 = struct.unpack_from("<II", data, 4 + 104)
    dxgi, dim, misc, array_size, misc2 = struct.unpack_from("<5I", data, 128)
    assert dxgi in DXGI and dim == 3 and array_size == 1
    cube = bool(misc & 0x4)
    assert cube == bool(caps2 & 0x200)
    if cube:
        assert caps2 & 0xFC00 == 0xFC00, "a cube must list all six faces"
    assert flags & 0x20000 and (mips > 1) <= bool(caps & 0x400000)
    itemsize = np.dtype(DXGI[dxgi]).itemsize
    assert pitch == width * 4 * itemsize
    faces = 6 if cube else 1
    p, out = 148, [[] for _ in range(faces)]
    for f in range(faces):
        for k in range(mips):
            w, h = max(1, width >> k), max(1, height >> k)
            n = w * h * 4
            out[f].append(np.frombuffer(data, DXGI[dxgi], n, p).reshape(h, w, 4).astype(np.float32))
            p += n * itemsize
    assert p == len(data), "data length"
    return {"dxgi": dxgi, "width": width, "height": height, "mips": mips, "cube": cube, "alpha_mode": misc2,
            "faces": out}


def synthetic_bake(size: int = 16, mips: int = 3, irr: int = 8, lut: int = 8, order: int = 2, sun: bool = False,
                   seed: int = 0, scale: float = 10.0):
    """A Bake of random arrays of the right shapes (the writers do not look at what they mean)."""
    from domega.engine.types import Bake, Sun

    rng = np.random.default_rng(seed)
    specular = [(scale * rng.random((6, size >> k, size >> k, 3))).astype(np.float32) for k in range(mips)]
    sh = rng.normal(size=((order + 1) ** 2, 3))
    s = Sun(direction=np.array([0.0, 0.6, 0.8]), irradiance=np.array([300.0, 280.0, 250.0]), illuminance=191.0,
            angular_diameter=0.53, cells=7) if sun else None
    return Bake(specular=specular, roughness=np.linspace(0.0, 1.0, mips), roughness_map="linear",
                irradiance=(scale * rng.random((6, irr, irr, 3))).astype(np.float32), sh=sh,
                sh_conventions={"threejs": sh[:9] * 0.5, "filament": sh[:9] * 0.25},
                lut=rng.random((lut, lut, 4)).astype(np.float32), sun=s,
                meta={"map": "synthetic.exr", "yaw": 30.0, "layout": "latlong", "env_power": np.array([1.0, 2.0, 3.0]),
                      "timings": {"total": np.float64(1.5)}})


# Independent twins of the KTX cube convention, written from issue 14's formula (not domega's code).

def ktx_face_st(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face, s, t) of world directions ``d`` (..., 3) under CONV-KTXCUBE; s, t in [-1, 1]."""
    d = np.asarray(d, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    face = np.where((ax >= ay) & (ax >= az), np.where(x > 0, 0, 1),
                    np.where(ay >= az, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    with np.errstate(divide="ignore", invalid="ignore"):
        # Invert each face's texel direction (module docstring)
        s = np.select([face == 0, face == 1, face == 2, face == 3, face == 4, face == 5],
                      [-z / ax, z / ax, x / ay, x / ay, x / az, -x / az])
        t = np.select([face == 0, face == 1, face == 2, face == 3, face == 4, face == 5],
                      [-y / ax, -y / ax, z / ay, -z / ay, -y / az, -y / az])
    return face, s, t


def ktx_texel_directions(n: int) -> np.ndarray:
    """Unit directions (6, n, n, 3) of the texel centres of an n x n KTX cube (CONV-KTXCUBE)."""
    c = 2.0 * (np.arange(n) + 0.5) / n - 1.0
    t, s = np.meshgrid(c, c, indexing="ij")  # t along rows (i), s along columns (j)
    one = np.ones_like(s)
    faces = [(one, -t, -s), (-one, -t, s), (s, one, t), (s, -one, -t), (s, -t, one), (-s, -t, -one)]
    d = np.stack([np.stack(f, axis=-1) for f in faces])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def lookup_bilinear(faces: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The cube ``faces`` (6, N, N, C) at directions ``d`` (..., 3), bilinear within a face."""
    n = faces.shape[1]
    face, s, t = ktx_face_st(d)
    # Continuous texel coordinates: texel j's centre is at s = 2(j + 1/2)/N - 1
    cx = np.clip((s + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0)
    cy = np.clip((t + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0)
    j0 = np.minimum(np.floor(cx).astype(np.int64), n - 1)
    i0 = np.minimum(np.floor(cy).astype(np.int64), n - 1)
    j1, i1 = np.minimum(j0 + 1, n - 1), np.minimum(i0 + 1, n - 1)
    fx, fy = (cx - j0)[..., None], (cy - i0)[..., None]
    top = faces[face, i0, j0] * (1.0 - fx) + faces[face, i0, j1] * fx
    bottom = faces[face, i1, j0] * (1.0 - fx) + faces[face, i1, j1] * fx
    return top * (1.0 - fy) + bottom * fy
