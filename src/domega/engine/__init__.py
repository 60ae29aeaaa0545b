"""Engine-ready image-based lighting: the split-sum bake (``domega prefilter``).

``types`` holds the data a bake produces (:class:`~.types.Bake`, :class:`~.types.Sun`); the numbers
are computed in this package from the exact reflection sums, and written to disk (KTX2, DDS, EXR,
glTF, ibl.json) by :mod:`domega.engine.formats`. The bake is plain arrays in domega's world frame
(CONV-FRAME); file layouts and face orders are the writers' business.
"""
