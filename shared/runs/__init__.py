"""Layer 4, runs: training configs and presets, vector envs, checkpoints, the training loop and
evaluation. Composes :mod:`shared.rl` and :mod:`shared.control`."""
