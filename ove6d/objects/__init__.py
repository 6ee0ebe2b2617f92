"""ShapeNet-like tabletop objects: procedural families, user meshes, ShapeNetCore, splits."""
