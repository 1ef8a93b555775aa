"""The shipped trained weights and their records, installed as package data (``arl.checkpoints``).

See README.md here and :mod:`arl.shared.experiments.shipped`.
"""
