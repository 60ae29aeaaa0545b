"""domega: image-based lighting that keeps its d(omega).

Implements Ben-Artzi (2005), "Approximating the Reflection Integral as a Summation: Where did the
d omega_i go?": the reflection sum R diag(Delta omega) F_r^T over exact partitions of the sphere,
its reduction to a few lights by selection matrices, and measurements of what each shortcut loses.
"""

__version__ = "0.1.0"
