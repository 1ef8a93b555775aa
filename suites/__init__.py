"""The committed scenario suites, installed as package data (``arl.suites``); see README.md here.

``arl evaluate --suite heldout_2d`` (a name, not a file) reads ``heldout_2d.json`` from this package,
wherever the toolkit is installed (:func:`arl.shared.task.scenario.resolve_suite_path`).
"""
