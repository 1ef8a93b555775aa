"""Pictures: scenes and trajectories, learning curves, comparison figures. Reads results; runs nothing."""

from pathlib import Path

from arl.shared.files import atomic_path

#: the picture formats the commands write (``arl plot --out``)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def save_figure(fig, path, dpi: int = 110, format: str | None = None) -> Path:
    """Lay out ``fig``, write it to ``path`` atomically (its folder made if needed) and close it; returns
    the path. The format is ``format``, else the file's suffix, else PNG."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=format or path.suffix.lstrip(".").lower() or "png")
    finally:
        plt.close(fig)
    return path
