"""One module per benchmark, each with ``run() -> dict[str, float]`` (see :mod:`pitrepro.bench`)."""

import contextlib
import time


@contextlib.contextmanager
def one_numerical_thread():
    """numpy's and scipy's BLAS (and any other runtime ``threadpoolctl`` finds) limited to one thread while inside,
    as in a sweep's workers (:func:`pitrepro.experiments.sweep.one_thread_per_worker`); yields the largest thread
    count of those runtimes (1).

    ``threadpoolctl`` limits the runtimes loaded when it is entered, so scipy's own OpenBLAS is loaded first (a
    benchmark imports scipy later, in its run).
    """
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS)
    from threadpoolctl import threadpool_info, threadpool_limits

    with threadpool_limits(limits=1):
        yield max((info["num_threads"] for info in threadpool_info()), default=1)


@contextlib.contextmanager
def timed_physics_steps(times: list):
    """While inside, every ``pybullet.stepSimulation`` call (through the module attribute, as
    :mod:`pitrepro.sim.world` makes it) appends its wall time (s) to ``times``; the function is restored after.

    Used to split a closed loop's time into the physics step and everything around it (the timer adds two clock
    reads per step, ~0.1 µs)."""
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
