"""The benchmarks' helpers (:mod:`pitrepro.build.benchmarks`): one numerical thread, the physics-step timer."""

import json
import os
import subprocess
import sys

import pytest


def test_the_one_thread_context_limits_scipys_blas_too():
    """The benchmarks' one-thread context also reaches a BLAS loaded inside it: entered before scipy is imported
    (as ``python -m pitrepro bench`` does), every BLAS runtime of numpy and scipy runs one thread inside it, and
    the thread variables it sets for later runtimes are restored after."""
    code = ("import json, os, sys\nfrom pitrepro.build.benchmarks import numerical_threads, one_numerical_thread\n"
            "before = 'scipy' in sys.modules\nfrom threadpoolctl import threadpool_info\n"
            "with one_numerical_thread():\n"
            "    import scipy.linalg\n"
            "    inside = [i['num_threads'] for i in threadpool_info()], numerical_threads()\n"
            "    env = os.environ['OPENBLAS_NUM_THREADS']\n"
            "print(json.dumps([before, inside, env, os.environ['OPENBLAS_NUM_THREADS']]))\n")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    scipy_loaded_before, (threads, largest), env_inside, env_after = json.loads(result.stdout)
    assert not scipy_loaded_before
    assert threads and set(threads) == {1} and largest == 1
    assert env_inside == "1" and env_after == "2"


@pytest.mark.slow
def test_timed_physics_steps_times_each_step_and_restores_pybullet():
    """The benchmarks' step timer records one wall time per physics step of a world and puts PyBullet's own
    function back afterwards, also when the timed code raises."""
    import pybullet

    from pitrepro.build.benchmarks import timed_physics_steps
    from pitrepro.sim.world import World, WorldConfig

    original = pybullet.stepSimulation
    with World(WorldConfig(tool="ring", arm_collisions=False, visual_shapes=False)) as world:
        with timed_physics_steps() as times:
            for _ in range(25):
                world.step()
        assert len(times) == 25 and all(0.0 < t < 1.0 for t in times)
        assert pybullet.stepSimulation is original
        with pytest.raises(RuntimeError, match="inside"):
            with timed_physics_steps():
                raise RuntimeError("inside")
        assert pybullet.stepSimulation is original
        world.step()  # PyBullet's own again
