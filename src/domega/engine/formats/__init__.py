"""File formats of an engine bake: bytes and pixels only, no numerics beyond a dtype conversion.

One module per format: :mod:`.ktx2` (KTX 2.0 cubemaps and 2D textures), :mod:`.dds` (DirectDraw
Surface with the DX10 header), :mod:`.exr` (one OpenEXR per face and mip, and lat-long EXRs),
:mod:`.gltf` (a glTF 2.0 document with ``EXT_lights_image_based``), :mod:`.ibl_json` (domega's
``ibl.json``). :mod:`domega.engine.export` writes them all for one :class:`~domega.engine.types.Bake`.
File layouts are written down in docs/conventions.md (CONV-IBLFILES); the face order and
orientation are CONV-KTXCUBE's.
"""

#: the six faces of a cube in KTX/Vulkan order (CONV-KTXCUBE), as tags in file names
FACE_TAGS = ("px", "nx", "py", "ny", "pz", "nz")
#: the pixel formats of ``--format``: (bytes per channel, NumPy dtype)
PIXEL_FORMATS = {"rgba16f": (2, "<f2"), "rgba32f": (4, "<f4")}
#: the largest finite half float: a texel above it is infinite in rgba16f
HALF_MAX = 65504.0
