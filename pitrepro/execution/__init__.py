"""Online execution of an invariant policy (Sec. II-B, Eqs. 23–27): :class:`PolicyExecutor` and the baseline
:class:`Replay`.

- :mod:`pitrepro.execution.executor`: the parameters, the executor, the replay, and :func:`reference_step`, the
  readable numpy reference of one period (start there);
- :mod:`pitrepro.execution._kernel`: the same period compiled (numba), on flat arrays, which
  :meth:`PolicyExecutor.step` runs.

Departures from the printed equations: ``docs/departures.md#online-execution``.
"""

from pitrepro.execution._kernel import (GUARD_TOLERANCE, RATE_FLOOR, qexp, rotation_vector, x_axis)
from pitrepro.execution.executor import (DEFAULT_DELTA, DEFAULT_LEAD_TIME, Command, ExecutorParams, ExecutorState,
                                         PolicyExecutor, Replay, ReplayCommand, moved_to_start, on_grid, reference_step,
                                         rest_phases, world_arc_length)
from pitrepro.quaternion import qconj, qmul, qrot  # scalar kernels, also importable from here

# private names other modules import from here (the compiled step and its helpers)
from pitrepro.execution._kernel import (_GUARD, _compose_cells, _invariances, _path_pose, _press, _qconj,  # noqa
                                        _qexp, _qmul, _qrot, _rotation_vector, _step, _x_axis)
from pitrepro.execution.executor import _check_position, _check_quaternion  # noqa: F401

__all__ = ["Command", "DEFAULT_DELTA", "DEFAULT_LEAD_TIME", "ExecutorParams", "ExecutorState", "GUARD_TOLERANCE",
           "PolicyExecutor", "RATE_FLOOR", "Replay", "ReplayCommand", "moved_to_start", "on_grid", "qconj", "qexp",
           "qmul", "qrot", "reference_step", "rest_phases", "rotation_vector", "world_arc_length", "x_axis"]
