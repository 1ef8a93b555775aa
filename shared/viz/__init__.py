"""Pictures: scenes and trajectories, learning curves, comparison figures. Reads results; runs nothing."""

from pathlib import Path


def save_figure(fig, path, dpi: int = 110, format: str | None = None) -> Path:
    """Lay out ``fig``, write it to ``path`` (its folder made if needed) and close it; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format=format)
    plt.close(fig)
    return path
