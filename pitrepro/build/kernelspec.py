"""The one kernel a Jupyter server of this project offers: "Python 3 (ipykernel)" of the Python running it.

A Jupyter server extension, so that the environment can switch it on for a plain ``jupyter lab``: a server
reads only the ``jpserver_extensions`` of the JSON files in ``etc/jupyter/jupyter_server_config.d/``, and
``.jupyter/server-config/pitrepro.json`` (installed there by ``pip install ./.jupyter``) enables this module.
When the server links it, before the server creates its kernelspec manager, it makes
:class:`EnvironmentKernelOnly` that manager. ``python -m pitrepro lab`` names the class directly
(``.jupyter/jupyter_server_config.py``). Kept apart from :mod:`pitrepro.build.lab`, so that the command line
does not import ``jupyter_client``.
"""

from jupyter_client.kernelspec import KernelSpecManager


class EnvironmentKernelOnly(KernelSpecManager):
    """Offer only the kernel of the Python that runs the server, "Python 3 (ipykernel)".

    No kernelspec folder is searched: a ``python3`` kernelspec installed for the user
    (``~/.local/share/jupyter/kernels/python3``, often pointing at another Python) would otherwise take the name
    of this environment's kernel, and other kernels could not import this checkout's pitrepro. The native
    kernel comes from ipykernel itself (``ensure_native_kernel``, on by default).
    """

    def _kernel_dirs_default(self):
        return []


def _jupyter_server_extension_points():
    return [{"module": "pitrepro.build.kernelspec"}]


def _link_jupyter_server_extension(serverapp):
    """Make :class:`EnvironmentKernelOnly` the server's kernelspec manager, unless one was configured."""
    if "kernel_spec_manager_class" not in serverapp.config.get("ServerApp", {}):
        serverapp.kernel_spec_manager_class = EnvironmentKernelOnly


def _load_jupyter_server_extension(serverapp):
    serverapp.log.info("pitrepro: only the kernel of %s is offered", serverapp.kernel_spec_manager_class.__name__)
