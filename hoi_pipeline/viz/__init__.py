"""Pictures for `hoi inspect --png`: overlays, projected boxes, top views, SDF slices and training curves."""
