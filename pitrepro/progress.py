"""Progress bars of the long loops: tqdm's notebook bar in a live Jupyter front end, its text bar elsewhere.

A loop that takes more than a few seconds (a sweep's trials, a series of closed-loop runs, a benchmark) shows
how far it is and when it will end. Where the bar is drawn decides how it is drawn:

- in a Jupyter kernel with a front end (JupyterLab, Notebook 7, VS Code; FAST mode included) it is
  ``tqdm.notebook``'s widget, redrawn as often as tqdm likes;
- anywhere else (a notebook executed by nbclient or nbconvert, a terminal, a log) it is ``tqdm``'s text bar on
  standard error. Where nobody watches it live (no terminal), it is redrawn at most every
  :data:`BATCH_INTERVAL` seconds, so that an executed notebook or a log holds a few lines per loop, not
  thousands; the notebook runner (:mod:`pitrepro.build.notebooks`) keeps only a bar's last state in a cell's
  output and repeats it on its own "still running" lines.

Every bar appears only once its loop has run for :data:`DELAY` seconds: short loops stay silent.
"""

import sys

from pitrepro.config import front_end

#: Seconds a loop runs before its bar appears.
DELAY = 2.0
#: Seconds between two redraws of a text bar that is not on a terminal (executed notebooks, logs, CI).
BATCH_INTERVAL = 10.0


def bar(iterable=None, total: int | None = None, desc: str = "", unit: str = "it", enabled: bool = True,
        leave: bool = True):
    """A tqdm progress bar over ``iterable`` (or of ``total`` steps, advanced by ``.update(n)``).

    Parameters
    ----------
    iterable : iterable, optional
        What the loop runs over; ``total`` defaults to its ``len`` when it has one.
    total : int, optional
        Number of steps (the ETA needs it).
    desc, unit : str
        Label before the bar and the name of one step (``"trial"``, ``"run"``).
    enabled : bool
        False: no bar at all (the iterable is passed through).
    leave : bool
        Keep the finished bar (True), or remove it (nested inner loops).

    Returns
    -------
    tqdm.tqdm
        ``tqdm.notebook.tqdm`` where :func:`pitrepro.config.front_end` holds, else ``tqdm.std.tqdm`` on standard error.
    """
    if total is not None and (int(total) != total or total < 0):
        raise ValueError(f"total must be a whole number >= 0, got {total!r}")
    options = dict(total=total, desc=desc, unit=unit, disable=not enabled, leave=leave, delay=DELAY)
    if enabled and front_end():
        from tqdm.notebook import tqdm

        return tqdm(iterable, **options)
    from tqdm.std import tqdm

    stream = sys.stderr
    on_terminal = bool(getattr(stream, "isatty", lambda: False)())
    if not on_terminal:
        options.update(mininterval=BATCH_INTERVAL, maxinterval=BATCH_INTERVAL, ncols=100)
    return tqdm(iterable, file=stream, **options)
