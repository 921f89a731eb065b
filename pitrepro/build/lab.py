"""``python -m pitrepro lab [JUPYTERLAB OPTION ...]``: JupyterLab on this checkout with the project's settings.

The notebooks are jupytext percent files (``notebooks/NN_name.py``). Plain ``jupyter lab`` opens a ``.py`` file
as text on a double-click, offers every kernel the user has installed and refuses to start as root; making it
do otherwise by hand (``jupytext-config set-default-viewer``) changes the user's own settings in ``~/.jupyter``
for every project. This command changes nothing outside the checkout: it starts the environment's JupyterLab
(``sys.executable -m jupyterlab``) with

- ``<checkout>/.jupyter`` first on ``JUPYTER_CONFIG_PATH`` (Jupyter's documented search path for configuration,
  read before ``~/.jupyter``), which holds two files: ``labconfig/default_setting_overrides.json`` makes
  jupytext's "Jupytext Notebook" the default viewer of Python files (the ``defaultViewers`` setting of
  ``@jupyterlab/docmanager-extension:plugin``, which jupyterlab_server reads from every ``labconfig`` folder on
  that path), and ``jupyter_server_config.py`` offers only the kernel of the Python running the server,
  "Python 3 (ipykernel)" (:mod:`pitrepro.build.kernelspec`), so that a ``python3`` kernelspec of another
  environment cannot take its place;
- the server's root at the checkout, whatever the current directory, and ``--allow-root`` when run as root;
- the checkout first on ``PYTHONPATH``, as the notebook runner does, so that the kernels of a second clone
  import that clone's ``pitrepro``.

``notebooks/jupytext.toml`` keeps the version numbers out of a saved notebook's header, so that opening, running
and saving a notebook leaves ``git status`` clean. Options after ``lab`` go to JupyterLab
unchanged (``--port 8890``, ``--no-browser``, ``--help-all``).

A plain ``jupyter lab`` gets the same viewer and kernel from the environment once ``pip install ./.jupyter``
has copied the two settings into its prefix (``.jupyter/pyproject.toml``: the viewer into JupyterLab's
``share/jupyter/lab/settings/overrides.d/``, the server extension :mod:`pitrepro.build.kernelspec` into
``etc/jupyter/jupyter_server_config.d/``); it still needs ``--allow-root`` as root.
"""

import os
import subprocess
import sys

from pitrepro.config import REPO_ROOT

#: Jupyter configuration folder of the checkout (put first on ``JUPYTER_CONFIG_PATH``).
CONFIG_DIR = REPO_ROOT / ".jupyter"


def lab_environment(base: dict | None = None) -> dict[str, str]:
    """Environment of the JupyterLab server: ``base`` (default ``os.environ``) with :data:`CONFIG_DIR` first on
    ``JUPYTER_CONFIG_PATH`` and the checkout first on ``PYTHONPATH`` (each path listed once)."""
    env = dict(os.environ if base is None else base)
    for name, first in (("JUPYTER_CONFIG_PATH", CONFIG_DIR), ("PYTHONPATH", REPO_ROOT)):
        rest = [p for p in env.get(name, "").split(os.pathsep) if p and os.path.abspath(p) != str(first)]
        env[name] = os.pathsep.join([str(first), *rest])
    return env


def lab_command(options: list[str], as_root: bool | None = None) -> list[str]:
    """Command line that starts JupyterLab at the checkout's root, with ``--allow-root`` when ``as_root``
    (default: the effective user is root) and ``options`` passed on unchanged."""
    if as_root is None:
        as_root = hasattr(os, "geteuid") and os.geteuid() == 0
    command = [sys.executable, "-m", "jupyterlab", f"--ServerApp.root_dir={REPO_ROOT}"]
    if as_root and "--allow-root" not in options:
        command.append("--allow-root")
    return command + list(options)


def run(args) -> int:
    """Replace this process by JupyterLab (POSIX), or run it and return its exit status."""
    try:
        import jupyterlab  # noqa: F401
    except ImportError:
        print("error: JupyterLab is not installed in this environment (pip install -r environment.txt)",
              file=sys.stderr)
        return 2
    command, env = lab_command(args.lab_options), lab_environment()
    sys.stdout.flush()
    sys.stderr.flush()
    if os.name == "posix":
        os.execve(command[0], command, env)
    return subprocess.call(command, env=env)


def add_parser(sub) -> None:
    """Register the ``lab`` command on the ``argparse`` subparsers ``sub``; every option after ``lab`` except
    ``-h`` is kept for JupyterLab."""
    lab = sub.add_parser(
        "lab", help="start JupyterLab on this checkout: a double-click opens notebooks/*.py as notebooks",
        description="Start this environment's JupyterLab at the checkout's root with the checkout's settings "
        "(.jupyter/, notebooks/jupytext.toml): a double-click opens notebooks/*.py as notebooks, only the kernel "
        "'Python 3 (ipykernel)' of this environment is offered, saving keeps the notebooks' headers; "
        "--allow-root as root. Every other option goes to JupyterLab (e.g. --port 8890 --no-browser).")
    parse_known_args = lab.parse_known_args

    def keep_unknown_options(args=None, namespace=None):
        namespace, extras = parse_known_args(args, namespace)
        namespace.lab_options = extras
        return namespace, []

    lab.parse_known_args = keep_unknown_options
    lab.set_defaults(func=run, lab_options=[])
