"""Figure functions, one module per paper stage; :func:`save_figure` is the single place figures are written."""

from pathlib import Path

import matplotlib

from pitrepro.config import figures_dir, stamp_fast


def save_figure(fig: "matplotlib.figure.Figure", name: str, dpi: int = 150) -> Path:
    """Save ``fig`` as ``<figures>/<name>.png`` and return the path (``name`` without extension).

    ``<figures>`` is :func:`pitrepro.config.figures_dir` (``figures/`` in full mode, ``build/figures-fast/`` under
    ``PITREPRO_FAST``, where the figure is stamped FAST so that a short run never passes for a published figure).
    """
    if not name or "/" in name or "\\" in name:
        raise ValueError(f"figure name must be a plain file stem, got {name!r}")
    path = figures_dir() / f"{name}.png"
    stamp_fast(fig)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def finish_figure(fig: "matplotlib.figure.Figure", save: str | None = None, tight: bool = True):
    """Lay out ``fig`` (unless ``tight=False``), save it with :func:`save_figure` when ``save`` names it; return it."""
    if tight:
        fig.tight_layout()
    if save:
        save_figure(fig, save)
    return fig
