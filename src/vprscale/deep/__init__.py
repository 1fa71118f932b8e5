"""The deep branch: curation, networks, model files, training and per-layer feature extraction."""
