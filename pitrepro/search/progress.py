"""The progress bar of the long search loops (the ergodic controller's run, the TT-cross, the sampling trials).

One helper for every search module, so that none of them imports another one for it: :func:`pitrepro.progress.bar`,
hidden in batch runs by default, shown only once a loop has taken 2 s.
"""

import sys

from pitrepro.config import live_kernel


def progress_bar(iterable, desc: str, unit: str, progress: bool | None = None):
    """:func:`pitrepro.progress.bar` over ``iterable``, which appears only once the loop has taken 2 s.

    ``progress=None`` shows it on a terminal or in a live Jupyter kernel (:func:`pitrepro.config.live_kernel`)
    and hides it in batch runs (nbclient, tests, pipes); True/False force it on/off.
    """
    from pitrepro.progress import bar

    if progress is None:
        progress = bool(getattr(sys.stderr, "isatty", lambda: False)()) or live_kernel()
    return bar(iterable, desc=desc, unit=unit, enabled=bool(progress), leave=False)
