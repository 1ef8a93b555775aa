"""Pictures: scenes and trajectories, learning curves, comparison figures. Reads results; runs nothing."""
