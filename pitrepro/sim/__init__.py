"""PyBullet simulation of the FR3 (:mod:`pitrepro.sim.fr3`, :mod:`pitrepro.sim.world`, :mod:`pitrepro.sim.scene`)."""
