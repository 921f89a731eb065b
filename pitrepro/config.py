"""Project-wide switches and paths.

``PITREPRO_FAST=1`` in the environment asks every notebook and long-running library call for a short run
(fewer trials, shorter simulations) so that the whole notebook set executes in a few minutes in CI.
"""

import os
from pathlib import Path

#: Root of the source checkout (the folder that holds ``pitrepro/``, ``notebooks/``, ``figures/``...).
REPO_ROOT = Path(__file__).resolve().parent.parent


def fast_mode() -> bool:
    """True when ``PITREPRO_FAST`` is set to a true value (``1``, ``true``, ``yes``)."""
    return os.environ.get("PITREPRO_FAST", "").strip().lower() in {"1", "true", "yes", "on"}


def pick(full, fast):
    """Return ``fast`` under ``PITREPRO_FAST=1`` and ``full`` otherwise (loop lengths, trial counts)."""
    return fast if fast_mode() else full


def figures_dir() -> Path:
    """Folder the paper figures are written to: ``$PITREPRO_FIGURES`` or ``<repo>/figures``; created on demand."""
    path = Path(os.environ.get("PITREPRO_FIGURES", REPO_ROOT / "figures"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def data_dir() -> Path:
    """Folder of the shipped data files (demonstrations, point clouds): ``<repo>/data``."""
    return REPO_ROOT / "data"


def notebooks_dir() -> Path:
    """Folder of the jupytext notebook sources: ``<repo>/notebooks``."""
    return REPO_ROOT / "notebooks"


def live_kernel() -> bool:
    """True in an interactive Jupyter kernel with a front end (sliders make sense there).

    False under ``PITREPRO_FAST``, under the notebook runner (``PITREPRO_BATCH=1``), and outside IPython, so
    that batch runs (nbclient, nbconvert, tests) show plain static outputs and can never wait on a widget.
    """
    if fast_mode() or os.environ.get("PITREPRO_BATCH", "").strip().lower() in {"1", "true", "yes", "on"}:
        return False
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"
