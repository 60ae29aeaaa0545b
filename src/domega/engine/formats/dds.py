"""DDS writer: a cubemap (or 2D texture) with all its mips, DX10 extended header, float RGBA.

Written against Microsoft's DDS documentation ("DDS_HEADER", "DDS_PIXELFORMAT",
"DDS_HEADER_DXT10", https://learn.microsoft.com/windows/win32/direct3ddds/dds-header):

* ``"DDS "``, then DDS_HEADER (124 bytes): flags CAPS | HEIGHT | WIDTH | PITCH | PIXELFORMAT |
  MIPMAPCOUNT, the pitch of a mip-0 row, the mip count; the pixel format is FOURCC ``DX10``;
  caps COMPLEX | TEXTURE | MIPMAP, caps2 CUBEMAP and all six faces for a cube;
* DDS_HEADER_DXT10: ``DXGI_FORMAT_R16G16B16A16_FLOAT`` (10) or ``DXGI_FORMAT_R32G32B32A32_FLOAT``
  (2), resource dimension TEXTURE2D (3), misc flag TEXTURECUBE (4) for a cube, array size 1,
  alpha mode OPAQUE (3: alpha is 1);
* the data: for each face in order +X, -X, +Y, -Y, +Z, -Z, its mips from the largest, each mip's
  rows top to bottom.

Direct3D samples a cube with the same major-axis table as Vulkan and OpenGL, so the faces hold the
same texels as the KTX2 file (CONV-KTXCUBE; CONV-IBLFILES).
"""

from __future__ import annotations

import struct

import numpy as np

from .ktx2 import rgba

DXGI_FORMATS = {"rgba16f": 10, "rgba32f": 2}
_DTYPES = {"rgba16f": "<f2", "rgba32f": "<f4"}

DDSD_CAPS, DDSD_HEIGHT, DDSD_WIDTH, DDSD_PITCH = 0x1, 0x2, 0x4, 0x8
DDSD_PIXELFORMAT, DDSD_MIPMAPCOUNT = 0x1000, 0x20000
DDPF_FOURCC = 0x4
DDSCAPS_COMPLEX, DDSCAPS_TEXTURE, DDSCAPS_MIPMAP = 0x8, 0x1000, 0x400000
DDSCAPS2_CUBEMAP = 0x200
DDSCAPS2_CUBEMAP_ALLFACES = 0x400 | 0x800 | 0x1000 | 0x2000 | 0x4000 | 0x8000
D3D10_RESOURCE_DIMENSION_TEXTURE2D = 3
DDS_RESOURCE_MISC_TEXTURECUBE = 0x4
DDS_ALPHA_MODE_OPAQUE = 3


def dds_bytes(levels: list, pixel_format: str = "rgba16f", cube: bool = True) -> bytes:
    """A DDS file of mip ``levels`` (level 0 first): (6, N, N, C) each for a cube, (H, W, C) for 2D."""
    dtype = _DTYPES[pixel_format]
    data = [rgba(level, dtype) for level in levels]
    if not cube:
        data = [d[None] for d in data]
    if any(d.ndim != 4 or d.shape[0] != (6 if cube else 1) for d in data):
        raise ValueError("a cube level must be (6, N, N, C), a 2D level (H, W, C)")
    height, width = data[0].shape[1:3]
    texel = 4 * np.dtype(dtype).itemsize
    flags = DDSD_CAPS | DDSD_HEIGHT | DDSD_WIDTH | DDSD_PITCH | DDSD_PIXELFORMAT | DDSD_MIPMAPCOUNT
    caps = DDSCAPS_TEXTURE | (DDSCAPS_COMPLEX | DDSCAPS_MIPMAP if len(data) > 1 or cube else 0)
    caps2 = DDSCAPS2_CUBEMAP | DDSCAPS2_CUBEMAP_ALLFACES if cube else 0
    pixelformat = struct.pack("<II4s5I", 32, DDPF_FOURCC, b"DX10", 0, 0, 0, 0, 0)
    header = struct.pack("<7I", 124, flags, height, width, width * texel, 0, len(data))
    header += b"\x00" * (11 * 4) + pixelformat + struct.pack("<5I", caps, caps2, 0, 0, 0)
    assert len(header) == 124
    dx10 = struct.pack("<5I", DXGI_FORMATS[pixel_format], D3D10_RESOURCE_DIMENSION_TEXTURE2D,
                       DDS_RESOURCE_MISC_TEXTURECUBE if cube else 0, 1, DDS_ALPHA_MODE_OPAQUE)
    body = b"".join(data[k][f].tobytes() for f in range(data[0].shape[0]) for k in range(len(data)))
    return b"DDS " + header + dx10 + body
