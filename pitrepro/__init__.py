"""pitrepro: a step-by-step reproduction of Nemec et al., *Robust Execution of Assembly Policies Using a
Pose Invariant Task Representation*.

Modules follow the paper: :mod:`pitrepro.quaternion` and :mod:`pitrepro.representation` (Sec. II-A),
:mod:`pitrepro.execution` (Sec. II-B), :mod:`pitrepro.control` (Sec. III), :mod:`pitrepro.search` (Sec. IV),
:mod:`pitrepro.sim` (the PyBullet Franka Research 3), :mod:`pitrepro.viz` (Meshcat).

Quaternions are numpy arrays in the order ``(w, x, y, z)`` everywhere in the library.
"""

__version__ = "0.1.0"
