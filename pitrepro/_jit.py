"""Compiled per-period kernels: :func:`kernel` is numba's ``njit`` with an on-disk cache.

The closed loop runs at 1 kHz, and at that rate the interpreter's cost of a few hundred scalar operations per
period (the controller, the executor, the thread's force law) is larger than the physics step itself. The few
functions on that path are written as plain Python on floats and small arrays and compiled by numba:

- their arithmetic is IEEE double precision in the order written (numba does not reorder or fuse operations
  unless asked to), so a kernel returns bit for bit what the same function returns uninterpreted;
- ``NUMBA_DISABLE_JIT=1`` in the environment runs every kernel as the plain Python it is (slow, but steppable
  in a debugger and the same numbers);
- compiled code is cached beside the module (``__pycache__``), so only the first process pays the compile time.
"""

import numba


def kernel(function):
    """``function`` compiled with ``numba.njit(cache=True)`` (module docstring)."""
    return numba.njit(cache=True)(function)
