"""Structure from motion: the reconstruction model, tracks and the incremental mapper."""
