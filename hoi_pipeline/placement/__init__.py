"""Placement of the object box relative to the reconstructed body: the body-anchored box and the learned correction (offset, dims, turn)."""
