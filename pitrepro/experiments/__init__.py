"""Closed-loop experiments on the simulated FR3.

- :mod:`pitrepro.experiments.episode`: the one episode runner (world, command source, controller, disturbance,
  stop rule -> :class:`~pitrepro.experiments.episode.Run`);
- scenarios of it: :mod:`pitrepro.experiments.rod` (the tilted rod of notebook 03) and
  :mod:`pitrepro.experiments.wire` (the ring-on-wire experiment of Sec. V, its conditions and ``run_trial``);
- :mod:`pitrepro.experiments.disturbances` (operator motion) and :mod:`pitrepro.experiments.sweep` (seeded trials
  over any executor).
"""
