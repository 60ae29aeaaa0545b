"""KTX 2.0 writer for uncompressed float textures: cubemaps and 2D textures with mip levels.

Written against the KTX 2.0 specification (Khronos, https://registry.khronos.org/KTX/specs/2.0/
ktxspec.v2.html) and the Khronos Data Format Specification 1.3 (basic descriptor block):

* file identifier, then the header: vkFormat, typeSize, pixelWidth, pixelHeight, pixelDepth = 0,
  layerCount = 0, faceCount (6 for a cube, else 1), levelCount, supercompressionScheme = 0;
* the index: DFD and key/value offsets and lengths, no supercompression global data;
* the level index, level 0 (the largest) first: byteOffset, byteLength, uncompressedByteLength;
* the DFD: one basic block, colour model RGBSDA, BT.709 primaries, linear transfer, four
  samples R, G, B, A, each a signed float (sampleLower -1.0, sampleUpper 1.0 as IEEE-754 single
  bit patterns, as KTX-Software's dfdutils writes them for every SFLOAT format);
* key/value data: ``KTXwriter``;
* the level data, smallest level first (spec Sec. 3.9), each level starting at a multiple of
  lcm(texel size, 4); within a level the faces in order +X, -X, +Y, -Y, +Z, -Z, each face's
  rows top to bottom (CONV-KTXCUBE, CONV-IBLFILES).

Formats: ``VK_FORMAT_R16G16B16A16_SFLOAT`` (97) and ``VK_FORMAT_R32G32B32A32_SFLOAT`` (109); RGB
input gets alpha 1.
"""

from __future__ import annotations

import math
import struct

import numpy as np

IDENTIFIER = b"\xabKTX 20\xbb\r\n\x1a\n"
VK_FORMATS = {"rgba16f": 97, "rgba32f": 109}
_DTYPES = {97: "<f2", 109: "<f4"}

# Khronos Data Format Specification: basic descriptor block constants
_KHR_DF_MODEL_RGBSDA = 1
_KHR_DF_PRIMARIES_BT709 = 1
_KHR_DF_TRANSFER_LINEAR = 1
_KHR_DF_SAMPLE_DATATYPE_FLOAT = 0x80
_KHR_DF_SAMPLE_DATATYPE_SIGNED = 0x40
_CHANNEL_IDS = (0, 1, 2, 15)  # R, G, B, A in the RGBSDA model
_FLOAT_MINUS_ONE, _FLOAT_ONE = 0xBF800000, 0x3F800000


def rgba(pixels: np.ndarray, dtype: str) -> np.ndarray:
    """``pixels`` (..., 3 or 4) as contiguous little-endian RGBA of ``dtype`` (alpha 1 if absent)."""
    a = np.asarray(pixels, dtype=np.float32)
    if a.shape[-1] == 3:
        a = np.concatenate([a, np.ones(a.shape[:-1] + (1,), np.float32)], axis=-1)
    if a.shape[-1] != 4:
        raise ValueError(f"pixels must have 3 or 4 channels, got shape {a.shape}")
    return np.ascontiguousarray(a.astype(dtype))


def _dfd(type_size: int) -> bytes:
    """The data format descriptor of four float channels of ``type_size`` bytes."""
    samples = b""
    for i, channel in enumerate(_CHANNEL_IDS):
        bits = 8 * type_size
        samples += struct.pack("<HBB4BII", i * bits, bits - 1,
                               channel | _KHR_DF_SAMPLE_DATATYPE_FLOAT | _KHR_DF_SAMPLE_DATATYPE_SIGNED,
                               0, 0, 0, 0, _FLOAT_MINUS_ONE, _FLOAT_ONE)
    block_size = 24 + len(samples)
    block = struct.pack("<IHH4B4B8B", 0, 2, block_size,  # vendorId 0 | descriptorType 0; version 2
                        _KHR_DF_MODEL_RGBSDA, _KHR_DF_PRIMARIES_BT709, _KHR_DF_TRANSFER_LINEAR, 0,
                        0, 0, 0, 0,  # texelBlockDimension: 1x1x1x1 (stored minus one)
                        4 * type_size, 0, 0, 0, 0, 0, 0, 0)  # bytesPlane0
    return struct.pack("<I", 4 + len(block) + len(samples)) + block + samples


def _kvd(writer: str) -> bytes:
    """Key/value data with the one ``KTXwriter`` entry, padded to 4 bytes."""
    entry = b"KTXwriter\x00" + writer.encode("utf-8") + b"\x00"
    out = struct.pack("<I", len(entry)) + entry
    return out + b"\x00" * (-len(out) % 4)


def ktx2_bytes(levels: list, pixel_format: str = "rgba16f", cube: bool = True, writer: str = "domega") -> bytes:
    """A KTX 2.0 file of mip ``levels``, level 0 first.

    For a cube each level is (6, N, N, C) in KTX face order (CONV-KTXCUBE); for a 2D texture
    (H, W, C). Sizes must halve from level to level (floor, at least 1).
    """
    vk = VK_FORMATS[pixel_format]
    dtype = _DTYPES[vk]
    type_size = np.dtype(dtype).itemsize
    data = [rgba(level, dtype) for level in levels]
    if cube:
        if any(d.ndim != 4 or d.shape[0] != 6 or d.shape[1] != d.shape[2] for d in data):
            raise ValueError("a cube level must be (6, N, N, C)")
        height, width = data[0].shape[1:3]
    else:
        if any(d.ndim != 3 for d in data):
            raise ValueError("a 2D level must be (H, W, C)")
        height, width = data[0].shape[:2]
    for k, d in enumerate(data):
        want = (max(1, height >> k), max(1, width >> k))
        got = d.shape[1:3] if cube else d.shape[:2]
        if tuple(got) != want:
            raise ValueError(f"level {k} is {got[0]}x{got[1]}, expected {want[0]}x{want[1]}")

    n = len(data)
    header_size = 12 + 9 * 4 + 4 * 4 + 2 * 8
    dfd = _dfd(type_size)
    kvd = _kvd(writer)
    dfd_offset = header_size + 24 * n
    kvd_offset = dfd_offset + len(dfd)
    end = kvd_offset + len(kvd)
    align = math.lcm(4 * type_size, 4)  # spec: lcm(texel block size, 4)
    # Place the levels, smallest first (spec: mip level data is ordered from smallest to largest)
    offsets = [0] * n
    for k in reversed(range(n)):
        end += -end % align
        offsets[k] = end
        end += data[k].nbytes

    out = bytearray()
    out += IDENTIFIER
    out += struct.pack("<9I", vk, type_size, width, height, 0, 0, 6 if cube else 1, n, 0)
    out += struct.pack("<4I2Q", dfd_offset, len(dfd), kvd_offset, len(kvd), 0, 0)
    for k in range(n):
        out += struct.pack("<3Q", offsets[k], data[k].nbytes, data[k].nbytes)
    out += dfd + kvd
    for k in reversed(range(n)):
        out += b"\x00" * (offsets[k] - len(out))
        out += data[k].tobytes()
    assert len(out) == end
    return bytes(out)
