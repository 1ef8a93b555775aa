"""Layer 5, experiments: the method comparison (Table I) and the 2D -> 3D promotion."""
