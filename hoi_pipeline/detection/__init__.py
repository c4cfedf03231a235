"""3D box detection of the human and the object: the single-stage detector network, its targets, losses, training and inference, and the category head on object crops."""
