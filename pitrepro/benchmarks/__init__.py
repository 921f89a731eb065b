"""One module per benchmark, each with ``run() -> dict[str, float]`` (see :mod:`pitrepro.bench`)."""

import contextlib
import os
import time


@contextlib.contextmanager
def one_numerical_thread():
    """numpy's and scipy's BLAS (and any other runtime ``threadpoolctl`` finds) limited to one thread while inside,
    and the thread variables of :func:`pitrepro.experiments.sweep.one_thread_per_worker` set to 1 for runtimes
    loaded inside (restored after), as in a sweep's workers.

    ``threadpoolctl`` limits the runtimes loaded when it is entered, so scipy's own OpenBLAS is loaded first (a
    benchmark imports scipy later, in its run). :func:`numerical_threads` tells what a run left.
    """
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS)
    from threadpoolctl import threadpool_limits

    from pitrepro.experiments.sweep import THREAD_VARIABLES

    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: "1" for name in THREAD_VARIABLES})
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def numerical_threads() -> int:
    """The largest thread count of the BLAS and OpenMP runtimes loaded now (``threadpoolctl``)."""
    from threadpoolctl import threadpool_info

    return max((info["num_threads"] for info in threadpool_info()), default=1)


@contextlib.contextmanager
def timed_physics_steps(times: list):
    """While inside, every ``pybullet.stepSimulation`` call (through the module attribute, as
    :mod:`pitrepro.sim.world` makes it) appends its wall time (s) to ``times``; the function is restored after.

    Used to split a closed loop's time into the physics step and everything around it; the timer adds a Python
    call and two clock reads to each step of the timed code. Single-threaded use only: it replaces the function
    for the whole process."""
    import pybullet

    original = pybullet.stepSimulation
    clock = time.perf_counter

    def timed(*args, **kwargs):
        start = clock()
        out = original(*args, **kwargs)
        times.append(clock() - start)
        return out

    pybullet.stepSimulation = timed
    try:
        yield times
    finally:
        pybullet.stepSimulation = original
