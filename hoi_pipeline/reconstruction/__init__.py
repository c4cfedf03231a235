"""The object's shape from the image: the autoregressive code transformer, its per-cell conditioning, teacher-forced training and decoding."""
