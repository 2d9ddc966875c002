"""A gecko-inspired dry-adhesive pad: a flat patch of microwedges on a foam backing that holds by adhesion."""
