"""Engine-ready image-based lighting: the split-sum bake (``domega prefilter``).

``types`` holds the data a bake produces (:class:`~.types.Bake`, :class:`~.types.Sun`); the numbers
are computed in this package from the exact reflection sums, and written to disk (KTX2, DDS, EXR,
glTF, ibl.json) by :mod:`domega.engine.formats`. The bake is plain arrays in domega's world frame
(CONV-FRAME); file layouts and face orders are the writers' business.

* :mod:`.prefilter`: :func:`~.prefilter.bake`, the specular chain by a bounded cut (CONV-PREFILTER),
  mip 0's box resample, the irradiance cube, the roughness mappings (CONV-ROUGHNESS);
* :mod:`.sh`: SH irradiance and its three.js / Filament forms (CONV-SH);
* :mod:`.dfg`: the DFG LUT by Gauss-Legendre quadrature (CONV-DFG);
* :mod:`.sun`: the sun cut into a directional light (CONV-SUN);
* :mod:`.split_sum`: the ``split-sum`` estimator, shading from a bake (CONV-SPLITSUM).
"""
