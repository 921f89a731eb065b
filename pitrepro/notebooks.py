"""Execute the jupytext notebooks (``notebooks/NN_name.py``, percent format) with nbclient.

The ``.py`` files are the only source; executed ``.ipynb`` files are build output written to
``build/notebooks/`` (not committed), so that a reader can open them with all outputs, including the static
Meshcat scenes.
"""

import contextlib
import os
from pathlib import Path

from pitrepro.config import REPO_ROOT, notebooks_dir


class NotebookError(RuntimeError):
    """A notebook cell raised; the message names the notebook, the cell and the cell's error."""


def list_notebooks() -> list[Path]:
    """All notebook sources ``notebooks/NN_*.py`` in number order."""
    return sorted(p for p in notebooks_dir().glob("[0-9][0-9]_*.py"))


def find_notebook(name: str) -> Path:
    """Resolve ``name`` (``"01"``, ``"01_pose_invariant_representation"`` or a path) to a notebook source."""
    candidate = Path(name)
    if candidate.suffix == ".py" and candidate.exists():
        return candidate.resolve()
    stem = candidate.stem if candidate.suffix == ".py" else name
    matches = [p for p in list_notebooks() if p.stem == stem or p.stem.split("_", 1)[0] == stem]
    if len(matches) != 1:
        known = ", ".join(p.stem for p in list_notebooks())
        raise ValueError(f"no unique notebook matches {name!r}; known notebooks: {known}")
    return matches[0]


@contextlib.contextmanager
def _environment(**values):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update({k: v for k, v in values.items()})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_notebook(name: str, fast: bool = True, timeout: int | None = None, output_dir: Path | None = None) -> Path:
    """Execute one notebook top to bottom and write the executed ``.ipynb``; return its path.

    Parameters
    ----------
    name : str
        Notebook name, number prefix (``"01"``) or path of the jupytext source.
    fast : bool
        Run with ``PITREPRO_FAST=1`` (short loops) when True.
    timeout : int, optional
        Seconds one cell may take before the run fails (default 600 in FAST mode, 3600 otherwise), so that a
        hung kernel fails the run instead of stalling CI.
    output_dir : Path, optional
        Where the executed notebook goes (default ``build/notebooks``).

    Raises
    ------
    NotebookError
        When a cell raises; the message holds the cell source and its traceback.
    """
    import jupytext
    import nbclient
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    source = find_notebook(name)
    notebook = jupytext.read(source)
    output_dir = Path(output_dir or REPO_ROOT / "build" / "notebooks")
    output_dir.mkdir(parents=True, exist_ok=True)
    target = output_dir / f"{source.stem}.ipynb"
    if timeout is None:
        timeout = 600 if fast else 3600
    client = nbclient.NotebookClient(
        notebook, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(source.parent)}}
    )
    env = {"PITREPRO_FAST": "1" if fast else "0"}
    try:
        with _environment(**env):
            client.execute()
    except CellExecutionError as error:
        raise NotebookError(f"notebook {source.name} failed:\n{error}") from None
    except (CellTimeoutError, DeadKernelError) as error:
        raise NotebookError(f"notebook {source.name} stopped: {type(error).__name__}: {error}") from None
    finally:
        import nbformat

        nbformat.write(notebook, target)
    return target
