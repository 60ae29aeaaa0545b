"""BRDFs with the cosine folded in (the seed's F_r), as sums of isotropic lobes.

One module per lobe family (:mod:`.lambert`, :mod:`.phong`, :mod:`.ggx`), each registering its
lobes with the spec parser on import; the interface and the sums are in :mod:`.model`.
"""

from .model import BRDF, Lobe, parse_brdf

# The built-in lobes register with the parser as they are imported: this order is the grammar's.
from .lambert import Lambert
from .phong import BlinnPhong, Phong
from .ggx import GGX

__all__ = ["BRDF", "GGX", "BlinnPhong", "Lambert", "Lobe", "Phong", "parse_brdf"]
