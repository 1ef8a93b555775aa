import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import arl.shared  # noqa: E402,F401  (registers the gymnasium ids)
