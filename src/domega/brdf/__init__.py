"""BRDFs with the cosine folded in (the seed's F_r), as sums of isotropic lobes.

One module per lobe family (:mod:`.lambert`, :mod:`.phong`, :mod:`.ggx`), each registering its
lobes with the spec parser on import; the interface and the sums are in :mod:`.model`.
"""

from .model import BRDF, Lobe, parse_brdf

# The built-in lobes register with the parser as they are imported: this order is the grammar's.
from .lambert import Lambert  # noqa: E402,I001
from .phong import BlinnPhong, Phong  # noqa: E402
from .ggx import GGX  # noqa: E402

__all__ = ["BRDF", "GGX", "BlinnPhong", "Lambert", "Lobe", "Phong", "parse_brdf"]
