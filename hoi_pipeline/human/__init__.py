"""The human: the Anny body model, interaction poses and IK for the synthetic data, the body regressor with its training, and the alignment of a regressed body into the camera."""
