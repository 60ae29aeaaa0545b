"""KTX2 files of a bake, read back by a parser of the KTX 2.0 specification (tests/ibl_readers.py)
and by the ``ktx-parse`` npm package under Node, never by domega's writer."""

from __future__ import annotations

import hashlib
import json
import subprocess

import numpy as np
import pytest

from domega.engine.formats.ktx2 import ktx2_bytes
from ibl_readers import read_ktx2, synthetic_bake
from node_support import NODE, NODE_MODULES, needs_node

# RGB values of the synthetic bake are in [0, 10): half floats keep 11 significant bits, so the
# round trip is exact to a relative 2^-11 (rounding to nearest: half of 2^-10)
HALF_RTOL = 2.0 ** -11


@pytest.mark.parametrize("fmt, vk, rtol", [("rgba16f", 97, HALF_RTOL), ("rgba32f", 109, 0.0)])
def test_cube_reads_back_by_the_spec(fmt, vk, rtol):
    bake = synthetic_bake(size=16, mips=5)
    k = read_ktx2(ktx2_bytes(bake.specular, fmt, cube=True, writer="domega test"))
    assert (k["vkFormat"], k["faces"], k["width"], k["height"], len(k["levels"])) == (vk, 6, 16, 16, 5)
    for level, want in zip(k["levels"], bake.specular):
        assert level.shape == want.shape[:3] + (4,)
        np.testing.assert_allclose(level[..., :3], want, rtol=rtol, atol=0)
        assert np.all(level[..., 3] == 1.0)
    dfd = k["dfd"]
    assert (dfd["model"], dfd["primaries"], dfd["transfer"]) == (1, 1, 1)  # RGBSDA, BT.709, linear
    assert dfd["bytes_plane0"] == 4 * k["typeSize"]
    assert [s["channel"] for s in dfd["samples"]] == [0, 1, 2, 15]
    bits = 8 * k["typeSize"]
    assert [s["bit_offset"] for s in dfd["samples"]] == [0, bits, 2 * bits, 3 * bits]
    assert all(s["float"] and s["signed"] and s["bits"] == bits and (s["lower"], s["upper"]) == (-1.0, 1.0)
               for s in dfd["samples"])
    assert k["kvd"]["KTXwriter"] == b"domega test\x00"


def test_lut_is_a_2d_texture():
    bake = synthetic_bake(lut=8)
    k = read_ktx2(ktx2_bytes([bake.lut], "rgba16f", cube=False))
    assert k["faces"] == 1 and len(k["levels"]) == 1 and k["levels"][0].shape == (8, 8, 4)
    np.testing.assert_allclose(k["levels"][0], bake.lut, rtol=HALF_RTOL, atol=2.0 ** -25)


def test_one_by_one_mip_and_face_order():
    # Each face holds its index: the file's face order is the order given (+X, -X, +Y, -Y, +Z, -Z)
    levels = [np.broadcast_to(np.arange(6.0)[:, None, None, None], (6, n, n, 3)) for n in (4, 2, 1)]
    k = read_ktx2(ktx2_bytes(levels, "rgba32f"))
    for level in k["levels"]:
        assert [float(level[f, 0, 0, 0]) for f in range(6)] == [0, 1, 2, 3, 4, 5]


def test_sizes_must_halve():
    with pytest.raises(ValueError, match="level 1"):
        ktx2_bytes([np.zeros((6, 8, 8, 3)), np.zeros((6, 8, 8, 3))])


_NODE_DUMP = r"""
const fs = require('fs'), crypto = require('crypto');
import(process.argv[1]).then(({ read }) => {
  const c = read(new Uint8Array(fs.readFileSync(process.argv[2])));
  const d = c.dataFormatDescriptor[0];
  console.log(JSON.stringify({
    vkFormat: c.vkFormat, typeSize: c.typeSize, pixelWidth: c.pixelWidth, pixelHeight: c.pixelHeight,
    pixelDepth: c.pixelDepth, layerCount: c.layerCount, faceCount: c.faceCount, levelCount: c.levelCount,
    supercompressionScheme: c.supercompressionScheme, keys: Object.keys(c.keyValue),
    writer: c.keyValue.KTXwriter,
    dfd: { colorModel: d.colorModel, colorPrimaries: d.colorPrimaries, transferFunction: d.transferFunction,
           bytesPlane: Array.from(d.bytesPlane), samples: d.samples.map(s => [s.bitOffset, s.bitLength, s.channelType]) },
    levels: c.levels.map(l => ({ bytes: l.levelData.byteLength, uncompressed: l.uncompressedByteLength,
      sha256: crypto.createHash('sha256').update(l.levelData).digest('hex') })),
  }));
});
"""


@needs_node("ktx-parse")
@pytest.mark.parametrize("fmt, vk", [("rgba16f", 97), ("rgba32f", 109)])
def test_ktx_parse_reads_the_cube(tmp_path, fmt, vk):
    bake = synthetic_bake(size=16, mips=5)
    path = tmp_path / "specular.ktx2"
    path.write_bytes(ktx2_bytes(bake.specular, fmt, writer="domega test"))
    module = NODE_MODULES / "ktx-parse" / "dist" / "index.mjs"
    out = subprocess.run([NODE, "-e", _NODE_DUMP, module.as_uri(), str(path)], capture_output=True, text=True,
                         timeout=60, check=True)
    c = json.loads(out.stdout)
    assert (c["vkFormat"], c["pixelWidth"], c["pixelHeight"], c["pixelDepth"], c["layerCount"], c["faceCount"],
            c["levelCount"], c["supercompressionScheme"]) == (vk, 16, 16, 0, 0, 6, 5, 0)
    assert c["typeSize"] == (2 if fmt == "rgba16f" else 4) and c["writer"] == "domega test"
    assert (c["dfd"]["colorModel"], c["dfd"]["colorPrimaries"], c["dfd"]["transferFunction"]) == (1, 1, 1)
    bits = 8 * c["typeSize"]
    assert c["dfd"]["samples"] == [[i * bits, bits - 1, ch | 0xC0] for i, ch in enumerate((0, 1, 2, 15))]
    dtype = "<f2" if fmt == "rgba16f" else "<f4"
    for k, level in enumerate(c["levels"]):
        rgba = np.concatenate([bake.specular[k], np.ones(bake.specular[k].shape[:3] + (1,))], axis=-1).astype(dtype)
        assert level["bytes"] == level["uncompressed"] == rgba.nbytes
        assert level["sha256"] == hashlib.sha256(rgba.tobytes()).hexdigest(), f"level {k}"
