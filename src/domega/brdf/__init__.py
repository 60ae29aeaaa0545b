"""BRDFs with the cosine folded in (the seed's F_r), as sums of isotropic lobes."""

from .model import BRDF, GGX, BlinnPhong, Lambert, Lobe, Phong, parse_brdf

__all__ = ["BRDF", "GGX", "BlinnPhong", "Lambert", "Lobe", "Phong", "parse_brdf"]
