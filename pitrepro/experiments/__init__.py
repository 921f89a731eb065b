"""Closed-loop experiments on the simulated FR3.

- :mod:`pitrepro.experiments.episode`: the one episode runner (world, command source, controller, disturbance,
  stop rule -> :class:`~pitrepro.experiments.episode.Run`);
- scenarios of it: :mod:`pitrepro.experiments.rod` (the tilted rod of notebook 03) and
  :mod:`pitrepro.experiments.wire` (the ring-on-wire experiment of Sec. V, its conditions and ``run_trial``),
  :mod:`pitrepro.experiments.bulb` (the bayonet bulb: vision, search by contact, insertion and lock) and
  :mod:`pitrepro.experiments.insertion` (Fig. 1 measured: a straight insertion with a wrong axis estimate);
- :mod:`pitrepro.experiments.disturbances` (operator motion) and :mod:`pitrepro.experiments.sweep` (seeded trials
  over any executor).
"""

from pitrepro.config import import_quietly as _import_quietly

_import_quietly("pybullet")  # pybullet prints its build time from C at import; keep it off the terminal
