# Jupyter server settings of this checkout, read when `python -m pitrepro lab` puts this folder first on
# JUPYTER_CONFIG_PATH (pitrepro/build/lab.py). `c` is the configuration object Jupyter passes to this file.
# The same settings reach a plain `jupyter lab` from server-config/pitrepro.json, installed into the environment
# by `pip install ./.jupyter` (pyproject.toml in this folder).
c.ServerApp.kernel_spec_manager_class = "pitrepro.build.kernelspec.EnvironmentKernelOnly"  # noqa: F821
c.KernelSpecManager.ensure_native_kernel = True  # noqa: F821
