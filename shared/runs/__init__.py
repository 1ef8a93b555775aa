"""Layer 4, runs: training configs and presets, vector envs, checkpoints, the training loop and
evaluation. Composes :mod:`arl.shared.rl` and :mod:`arl.shared.control`."""
