"""The shape prior: the PVQ-VAE over SDF patches (after AutoSDF), its training loop, SDF grids of meshes, encoding to codebook indices and decoding back."""
