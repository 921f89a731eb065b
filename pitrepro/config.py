"""Project-wide switches and paths.

Switches (environment variables, true for ``1``, ``true``, ``yes``, ``on``):

- ``PITREPRO_FAST=1`` asks every notebook and long-running library call for a short run (fewer trials, shorter
  simulations) so that the whole notebook set executes in a few minutes in CI. FAST figures never go to
  ``figures/``: they are written to ``build/figures-fast/`` and carry a visible "FAST" stamp.
- ``PITREPRO_BATCH=1`` marks a batch run (set by :mod:`pitrepro.build.notebooks` for every kernel it starts):
  notebooks show static outputs instead of widgets.
- ``PITREPRO_FIGURES=DIR`` overrides the figure folder (its ``numbers/`` subfolder holds the numbers files of
  :mod:`pitrepro.build.numbers`).

Paths are those of the checkout this module was imported from (:data:`REPO_ROOT`), so a run from a second clone
writes into that clone's folders.
"""

import importlib
import os
import sys
from pathlib import Path

#: Root of the source checkout (the folder that holds ``pitrepro/``, ``notebooks/``, ``figures/``...).
REPO_ROOT = Path(__file__).resolve().parent.parent

_TRUE = {"1", "true", "yes", "on"}

#: Program or module names in the command line of the process that started a kernel which mark a batch executor
#: (nbconvert, ``jupyter execute`` of nbclient, papermill, ``jupytext --execute``, pytest with nbmake/nbval).
BATCH_LAUNCHERS = frozenset({"nbconvert", "jupyter-nbconvert", "jupyter-execute", "nbclient", "papermill",
                             "jupytext", "pytest", "py.test", "nbmake"})


def _flag(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in _TRUE


def fast_mode() -> bool:
    """True when ``PITREPRO_FAST`` is set to a true value (``1``, ``true``, ``yes``, ``on``)."""
    return _flag("PITREPRO_FAST")


def batch_mode() -> bool:
    """True when ``PITREPRO_BATCH`` is set to a true value (the notebook runner sets it for its kernels)."""
    return _flag("PITREPRO_BATCH")


def pick(full, fast):
    """Return ``fast`` under ``PITREPRO_FAST=1`` and ``full`` otherwise (loop lengths, trial counts)."""
    return fast if fast_mode() else full


def figures_dir(fast: bool | None = None) -> Path:
    """Folder the figures are written to; created on demand.

    ``$PITREPRO_FIGURES`` when set; otherwise ``<repo>/figures`` for full runs and ``<repo>/build/figures-fast``
    for FAST runs (``fast`` defaults to :func:`fast_mode`), so that a short run never overwrites a published
    figure.
    """
    override = os.environ.get("PITREPRO_FIGURES", "").strip()
    path = Path(override) if override else default_figures_dir(fast)
    path.mkdir(parents=True, exist_ok=True)
    return path


def default_figures_dir(fast: bool | None = None) -> Path:
    """``<repo>/figures`` for full runs, ``<repo>/build/figures-fast`` for FAST runs (``$PITREPRO_FIGURES`` ignored)."""
    fast = fast_mode() if fast is None else fast
    return REPO_ROOT / "build" / "figures-fast" if fast else REPO_ROOT / "figures"


def numbers_dir(fast: bool | None = None) -> Path:
    """Folder of the numbers files (:mod:`pitrepro.build.numbers`): ``numbers/`` beside the figures; made on demand."""
    path = figures_dir(fast) / "numbers"
    path.mkdir(parents=True, exist_ok=True)
    return path


def build_dir() -> Path:
    """Folder of build output (executed notebooks, FAST figures, the HTML site): ``<repo>/build``."""
    return REPO_ROOT / "build"


def data_dir() -> Path:
    """Folder of the shipped data files (demonstrations): ``<repo>/data`` in a checkout, the package's ``_data``
    in a non-editable install (``pip install .`` copies ``data/*.csv`` there)."""
    checkout = REPO_ROOT / "data"
    return checkout if checkout.is_dir() else Path(__file__).resolve().parent / "_data"


def notebooks_dir() -> Path:
    """Folder of the jupytext notebook sources: ``<repo>/notebooks``."""
    return REPO_ROOT / "notebooks"


def _launcher_file(name: str) -> bytes:
    """``/proc/$JPY_PARENT_PID/<name>`` of the process that started this kernel, or ``b""`` when unknown."""
    pid = os.environ.get("JPY_PARENT_PID", "").strip()
    if not pid.isdigit():
        return b""
    try:
        return Path(f"/proc/{pid}/{name}").read_bytes()
    except OSError:
        return b""


def _launcher_command_line() -> list[str]:
    """Command line of the process that started this kernel (``$JPY_PARENT_PID``), or ``[]`` when unknown."""
    return [token.decode(errors="replace") for token in _launcher_file("cmdline").split(b"\0") if token]


def _launcher_runs_pytest() -> bool:
    """True when the process that started this kernel is a pytest process: pytest (8.2 and later) sets
    ``PYTEST_VERSION`` in its own environment, which a pytest-xdist worker (whose command line is execnet's, not
    pytest's) holds too. Read from ``/proc/$JPY_PARENT_PID/environ`` (Linux, the same user)."""
    return any(entry.startswith(b"PYTEST_VERSION=") for entry in _launcher_file("environ").split(b"\0"))


def _started_by_batch_executor() -> bool:
    if _launcher_runs_pytest():
        return True
    for token in _launcher_command_line():
        name = Path(token).name.lower()
        for suffix in (".exe", ".py"):
            name = name.removesuffix(suffix)
        if name in BATCH_LAUNCHERS:
            return True
    return False


def live_kernel() -> bool:
    """True in an interactive Jupyter kernel with a front end, where sliders make sense.

    The rule, checked in this order:

    1. False under ``PITREPRO_FAST=1`` and under ``PITREPRO_BATCH=1`` (which :mod:`pitrepro.build.notebooks` sets
       for every kernel it starts);
    2. False outside a Jupyter kernel (plain Python, a terminal IPython: no ``ZMQInteractiveShell``);
    3. False when the process that started the kernel is a known batch executor: a program or module name in
       its command line (read from ``/proc/$JPY_PARENT_PID/cmdline``, Linux only) is one of
       :data:`BATCH_LAUNCHERS`, which covers a plain ``jupyter nbconvert --execute``, ``jupyter execute``,
       papermill, ``jupytext --execute`` and pytest, or its environment is a pytest process's (a pytest-xdist
       worker's command line is execnet's);
    4. True otherwise (JupyterLab, Notebook 7, VS Code, Voilà).

    No environment variable tells the two apart by itself: jupyter_server sets ``JPY_SESSION_NAME`` for the
    kernels of its sessions, but nbconvert's ``--execute`` sets it too, and jupyter_client sets
    ``JPY_PARENT_PID`` for every kernel it launches. Hence step 3; where it cannot tell (no ``/proc``), a batch
    run outside :mod:`pitrepro.build.notebooks` should set ``PITREPRO_BATCH=1``.
    """
    return not fast_mode() and front_end()


def front_end() -> bool:
    """True in a Jupyter kernel with a live front end, where a notebook widget can be drawn.

    The rule of :func:`live_kernel` without its FAST-mode condition (a short run in JupyterLab still has a front
    end): False under ``PITREPRO_BATCH=1``, outside a ``ZMQInteractiveShell`` and when a batch executor
    (nbconvert, papermill, pytest...) started the kernel.
    """
    if batch_mode():
        return False
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    if shell is None or type(shell).__name__ != "ZMQInteractiveShell":
        return False
    return not _started_by_batch_executor()


def import_quietly(name: str):
    """Import module ``name`` with the process's standard output and error (file descriptors 1 and 2) sent to
    ``/dev/null``.

    For extension modules that print from C at import (pybullet prints its build time on standard error):
    under Jupyter such lines reach the cell's output through the kernel's captured file descriptors. The C
    library's buffers are flushed before the descriptors are restored, so nothing printed during the import
    leaks out later; a Python exception raised by the import propagates as usual. An already imported module
    is returned as is.
    """
    if name in sys.modules:
        return sys.modules[name]
    try:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        saved = [os.dup(1), os.dup(2)]
    except (OSError, ValueError, AttributeError):  # no usable descriptors (embedded interpreters)
        return importlib.import_module(name)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        return importlib.import_module(name)
    finally:
        _flush_c_stdio()
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


def _flush_c_stdio() -> None:
    try:
        import ctypes

        libc = ctypes.CDLL(None) if os.name != "nt" else ctypes.cdll.msvcrt
        libc.fflush(None)
    except (OSError, AttributeError):
        pass


def stamp_fast(fig) -> None:
    """Write a large, translucent "FAST" across a matplotlib figure when :func:`fast_mode` is on (else nothing).

    Called on every saved figure so that a short-run figure can never pass for a published one.
    """
    if not fast_mode():
        return
    if any(getattr(t, "get_gid", lambda: None)() == "pitrepro-fast-stamp" for t in fig.texts):
        return
    fig.text(0.5, 0.5, "FAST run, not a published figure", gid="pitrepro-fast-stamp", ha="center",
             va="center", rotation=20, fontsize=28, color="red", alpha=0.35, weight="bold", zorder=1000)
