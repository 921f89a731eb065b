"""One module per benchmark, each with ``run() -> dict[str, float]`` (see :mod:`pitrepro.bench`)."""

import contextlib
import time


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
