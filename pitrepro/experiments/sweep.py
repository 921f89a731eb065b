"""Monte Carlo sweeps: seeded trials mapped over any :class:`concurrent.futures.Executor`, as a table.

A sweep runs ``trial(condition, amplitude_deg, seed, **kwargs) -> dict`` for every cell ``(condition,
amplitude)`` and every seed (e.g. :func:`pitrepro.experiments.wire.run_trial`, the ring-on-wire experiment of
Sec. V).  The trial must be a picklable top-level function and a deterministic function of its arguments; the
table is then the same whatever executor runs it and with however many workers: rows are ordered by
condition, amplitude and seed, never by completion. (A trial's numerical libraries must then also use the same
number of threads everywhere: the default pool's workers and dask's use one, :func:`one_thread_per_worker`.)

- :func:`run_sweep` maps the trials (default: a :class:`~concurrent.futures.ProcessPoolExecutor` with one
  worker per core; a ``dask.distributed`` ``Client(...).get_executor()`` works unchanged), with a progress bar
  and an ETA (:func:`pitrepro.progress.bar`), and writes the table as CSV (:func:`pitrepro.report.write_csv`);
- :func:`cells` lists the trials in table order; :func:`default_executor` is the pool, each worker on one
  numerical thread (:func:`one_thread_per_worker`).

Summaries and tables of the result (Wilson intervals, CSV, Markdown) are in :mod:`pitrepro.report`.
"""

import concurrent.futures
import contextlib
import math
import multiprocessing
import os

import numpy as np

from pitrepro.report import plain, write_csv


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


#: The environment variables that :func:`one_thread_per_worker` sets: the thread counts of the BLAS and OpenMP
#: runtimes (numpy's and scipy's OpenBLAS, open3d's OpenMP) that a worker loads after it starts.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _one_thread():
    """Limit this process to one thread of numerical work; returns what to restore: the previous values of
    :data:`THREAD_VARIABLES` (None: unset) and the ``threadpoolctl`` limiter."""
    from threadpoolctl import threadpool_limits

    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: "1" for name in THREAD_VARIABLES})
    return saved, threadpool_limits(limits=1)


@contextlib.contextmanager
def one_numerical_thread():
    """:func:`one_thread_per_worker` while inside, for the calling process (e.g. a benchmark); the thread counts
    and variables are restored after."""
    saved, limiter = _one_thread()
    try:
        yield
    finally:
        limiter.restore_original_limits()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def one_thread_per_worker() -> None:
    """Keep this process to one thread of numerical work: the initializer of :func:`default_executor`'s workers.

    A pool already runs one worker per core. A worker's own BLAS or OpenMP threads then only compete with the other
    workers for the cores, and OpenBLAS's idle threads spin for a while after each multithreaded call (a large
    matrix product in a trial's set-up keeps one spinning into the trial's loop). The runtimes already loaded
    are limited with ``threadpoolctl``; those loaded later read :data:`THREAD_VARIABLES`. A single-threaded BLAS
    rounds some products differently from a multithreaded one, so every worker computing on one thread (as dask's
    workers do too) is also what makes a trial's numbers the same on any executor and machine core count.
    """
    _one_thread()


def default_executor(max_workers: int | None = None) -> concurrent.futures.ProcessPoolExecutor:
    """A process pool of ``max_workers`` (default :func:`default_workers`) started by a fork server where the
    platform has one (a plain fork of a Jupyter kernel copies its threads' locks), else by spawning; each worker
    does its numerical work on one thread (:func:`one_thread_per_worker`).

    Trials must then be importable top-level functions (as :func:`pitrepro.experiments.wire.run_trial`), and a
    script that starts a sweep must do so under ``if __name__ == "__main__":`` (the workers import the main
    module; notebooks and ``python -c`` need nothing).
    """
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return concurrent.futures.ProcessPoolExecutor(max_workers=max_workers or default_workers(),
                                                  mp_context=multiprocessing.get_context(method),
                                                  initializer=one_thread_per_worker)


def cells(conditions, amplitudes, seeds) -> list[tuple]:
    """The ``(condition, amplitude_deg, seed)`` of every trial, in table order.

    ``seeds`` is a count ``n`` (seeds ``0 .. n-1``) or an iterable of integer seeds.
    """
    conditions, amplitudes = list(conditions), [float(a) for a in amplitudes]
    seeds = list(range(seeds)) if isinstance(seeds, (int, np.integer)) else [int(s) for s in seeds]
    if not conditions or not amplitudes or not seeds:
        raise ValueError("conditions, amplitudes and seeds must not be empty")
    if any(not math.isfinite(a) or a < 0.0 for a in amplitudes):
        raise ValueError(f"amplitudes must be finite and >= 0, got {amplitudes}")
    for name, values in (("conditions", conditions), ("amplitudes", amplitudes), ("seeds", seeds)):
        if len(set(values)) != len(values):
            raise ValueError(f"{name} must not repeat, got {values}")
    return [(c, a, s) for c in conditions for a in amplitudes for s in seeds]


def _row(key, result):
    if not isinstance(result, dict):
        raise ValueError(f"a trial must return a dict, trial {key} returned {type(result).__name__}")
    condition, amplitude, seed = key
    result = {k: plain(v) for k, v in result.items()}
    given = {"condition": condition, "amplitude_deg": amplitude, "seed": seed}
    for name, value in given.items():  # a trial may echo its arguments, but not contradict them
        if name in result and result.pop(name) != value:
            raise ValueError(f"trial {key} returned {name} different from its argument")
    return {**given, **result}


def run_sweep(trial, conditions, amplitudes, seeds, executor: concurrent.futures.Executor | None = None,
              max_workers: int | None = None, csv_path=None, progress: bool | None = None, desc: str = "trials",
              record_errors: tuple = (), **trial_kwargs) -> list[dict]:
    """Run ``trial(condition, amplitude_deg, seed, **trial_kwargs)`` for every cell and seed.

    Parameters
    ----------
    trial : callable
        A picklable top-level function returning a dict of results (numbers, strings, bools, None).
    conditions, amplitudes : sequence
        The cells are their product; amplitudes in degrees (>= 0).
    seeds : int or sequence of int
        A count ``n`` (seeds ``0 .. n-1``) or the seeds; the same seeds in every cell (paired comparison).
    executor : concurrent.futures.Executor, optional
        Any executor (thread or process pool, ``dask.distributed.Client.get_executor()``...); it is left
        running.  Default: :func:`default_executor` (a process pool of ``max_workers``, default one per core),
        shut down at the end.
    max_workers : int, optional
        Only for the default pool.
    csv_path : str or Path, optional
        Write the table there (:func:`write_csv`).
    progress : bool, optional
        A progress bar with an ETA, shown once the sweep has taken 2 s (:func:`pitrepro.progress.bar`: the
        notebook bar in a live Jupyter kernel, a text bar on standard error elsewhere, redrawn sparsely where
        no terminal shows it); default (None) and True: shown; False: none.
    record_errors : tuple of exception types
        A trial raising one of these becomes a failed row, ``success=False`` and ``failure="<Type>: <message>"``
        (e.g. ``(SimulationDiverged,)``: a physical outcome); any other exception ends the sweep.

    Returns
    -------
    list of dict
        One row per trial, ordered by condition, amplitude and seed (the order of the arguments):
        ``condition``, ``amplitude_deg``, ``seed``, then the trial's keys.
    """
    if not callable(trial):
        raise ValueError(f"trial must be callable, got {trial!r}")
    keys = cells(conditions, amplitudes, seeds)
    if max_workers is not None and (int(max_workers) != max_workers or max_workers < 1):
        raise ValueError(f"max_workers must be an integer >= 1, got {max_workers!r}")
    own = executor is None
    if own:
        executor = default_executor(max_workers)
    results, futures = {}, {}
    try:
        for key in keys:
            futures[executor.submit(trial, *key, **trial_kwargs)] = key
        bar = _progress(len(keys), desc, progress)
        try:
            for future in concurrent.futures.as_completed(futures):
                try:
                    results[futures[future]] = future.result()
                except tuple(record_errors) as error:
                    results[futures[future]] = {"success": False, "failure": f"{type(error).__name__}: {error}"}
                bar.update(1)
        finally:
            bar.close()
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    rows = [_row(key, results[key]) for key in keys]
    if csv_path is not None:
        write_csv(rows, csv_path)
    return rows


def _progress(total, desc, enabled):
    from pitrepro.progress import bar

    return bar(total=total, desc=desc, unit="trial", enabled=enabled is None or bool(enabled))
