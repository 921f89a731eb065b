"""Compiled per-period kernels: :func:`kernel` is numba's ``njit`` with an on-disk cache.

The closed loop runs at 1 kHz, and at that rate the interpreter's cost of a few hundred scalar operations per
period (the controller, the executor, the thread's force law) is larger than the physics step itself. The few
functions on that path are written as plain Python on floats and small arrays and compiled by numba:

- their arithmetic is IEEE double precision in the order written (numba does not reorder or fuse operations
  unless asked to), so a kernel returns bit for bit what the same function returns uninterpreted;
- ``NUMBA_DISABLE_JIT=1`` in the environment runs every kernel as the plain Python it is (slow, but steppable
  in a debugger and the same numbers);
- one exception: compiled, ``x ** 2`` is ``x * x``, while the interpreter calls the C library's ``pow``; the two
  differ in the last bit for some arguments, so a kernel squares with :func:`square` where the interpreted code
  had ``** 2``;
- compiled code is cached on disk, so only the first process pays the compile time. numba checks only the
  time stamp of the file a kernel is defined in, not of the kernels it calls from other modules; so the cache
  lives in a folder named by a hash of all of pitrepro's sources (under ``$XDG_CACHE_HOME`` or ``~/.cache``,
  ``pitrepro/numba/<hash>``): any edit to the package compiles afresh. ``NUMBA_CACHE_DIR`` set in the
  environment takes precedence (and then the cache is the user's to clear).
"""

import hashlib
import os
from pathlib import Path

import numba
from llvmlite import ir
from numba import types
from numba.extending import intrinsic, overload


def _cache_dir() -> Path:
    """``<cache home>/pitrepro/numba/<hash of the package's sources>`` (module docstring)."""
    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return home / "pitrepro" / "numba" / digest.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(_cache_dir())


def kernel(function):
    """``function`` compiled with ``numba.njit(cache=True)`` (module docstring)."""
    return numba.njit(cache=True)(function)


def square(x):
    """``x ** 2`` as the interpreter computes it, also inside a kernel: the C library's ``pow(x, 2)``.

    Compiled, ``x ** 2`` would become ``x * x``, which differs from ``pow(x, 2.0)`` in the last bit for some
    arguments; this calls ``pow`` itself (:func:`_libm_pow`), so a kernel keeps the interpreter's bits. For finite
    ``|x| < 1e154`` (beyond, the interpreter raises ``OverflowError`` where the kernel returns inf).
    """
    return float(x) ** 2.0  # floats: numpy's own scalar ** 2 is x * x


@intrinsic
def _libm_pow(typingctx, x, y):
    """A call of the C library's ``pow(x, y)`` that the compiler does not replace (``nobuiltin``: no ``x * x``)."""
    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType(), ir.DoubleType()])
        fn = builder.module.globals.get("pow")
        if fn is None:
            fn = ir.Function(builder.module, fnty, "pow")
        fn.attributes.add("nobuiltin")
        return builder.call(fn, args)

    return types.float64(types.float64, types.float64), codegen


@overload(square)
def _square_compiled(x):
    def implementation(x):
        return _libm_pow(float(x), 2.0)

    return implementation
