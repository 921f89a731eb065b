"""Monte Carlo sweeps: seeded trials mapped over any :class:`concurrent.futures.Executor`, as a table.

A sweep runs ``trial(condition, amplitude_deg, seed, **kwargs) -> dict`` for every cell ``(condition,
amplitude)`` and every seed (e.g. :func:`pitrepro.experiments.wire.run_trial`, the ring-on-wire experiment of
Sec. V).  The trial must be a picklable top-level function and a deterministic function of its arguments; the
table is then the same whatever executor runs it and with however many workers: rows are ordered by
condition, amplitude and seed, never by completion. (A trial's numerical libraries must then also use the same
number of threads everywhere: the default pool's workers and dask's use one, :func:`one_thread_per_worker`.)

- :func:`run_sweep` maps the trials (default: a :class:`~concurrent.futures.ProcessPoolExecutor` with one
  worker per core; a ``dask.distributed`` ``Client(...).get_executor()`` works unchanged), with a
  ``tqdm.auto`` progress bar, and writes the table as CSV;
- :func:`summarize` gives one row per cell: success rate with its 95 % Wilson interval
  (:func:`wilson_interval`) and contact-force statistics;
- :func:`write_csv` / :func:`read_csv` store the table (a list of dicts) as CSV and read it back with types;
  :func:`markdown_table` prints it in a notebook.
"""

import concurrent.futures
import contextlib
import csv
import math
import multiprocessing
import os
from pathlib import Path
from statistics import NormalDist

import numpy as np


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``successes / n``.

    ``(p̂ + z²/2n ± z sqrt(p̂(1-p̂)/n + z²/4n²)) / (1 + z²/n)`` with ``z`` the two-sided normal quantile of
    ``confidence``; it stays inside ``[0, 1]`` and is not degenerate at 0 or ``n`` successes.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if isinstance(successes, bool) or int(successes) != successes or not 0 <= successes <= n:
        raise ValueError(f"successes must be an integer in [0, n={n}], got {successes!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = successes / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exactly 0 and 1 at the ends
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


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
    result = {k: _plain(v) for k, v in result.items()}
    given = {"condition": condition, "amplitude_deg": amplitude, "seed": seed}
    for name, value in given.items():  # a trial may echo its arguments, but not contradict them
        if name in result and result.pop(name) != value:
            raise ValueError(f"trial {key} returned {name} different from its argument")
    return {**given, **result}


def _plain(value):
    """numpy scalars as Python numbers (so that tables compare and print alike)."""
    if isinstance(value, np.generic):
        return value.item()
    return value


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
        A ``tqdm.auto`` progress bar, shown once the sweep has taken 2 s; default (None): on a terminal or in a
        live Jupyter kernel (:func:`pitrepro.config.live_kernel`), hidden in batch runs (nbclient, tests).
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
    import sys

    from tqdm.auto import tqdm

    from pitrepro.config import live_kernel

    if enabled is None:
        enabled = bool(getattr(sys.stderr, "isatty", lambda: False)()) or live_kernel()
    return tqdm(total=total, desc=desc, unit="trial", disable=not enabled, leave=True, delay=2.0)


def summarize(rows, success_key: str = "success", force_key: str = "contact_force_p99_N",
              confidence: float = 0.95) -> list[dict]:
    """One row per ``(condition, amplitude_deg)`` cell of a sweep table, in table order.

    Returns
    -------
    list of dict
        ``condition``, ``amplitude_deg``, ``n``, ``successes``, ``success_rate``, ``ci_low``, ``ci_high`` (the
        Wilson interval at ``confidence``) and, over the cell's runs, the median and the largest of each run's
        ``force_key`` (``force_median_N``, ``force_max_N``; the 99th-percentile contact force of each run by
        default); a cell whose runs lack ``force_key`` gets None there.
    """
    groups = {}
    for row in rows:
        if success_key not in row:
            raise ValueError(f"row {row.get('condition')!r}/{row.get('amplitude_deg')!r}/{row.get('seed')!r} "
                             f"has no {success_key!r}")
        groups.setdefault((row["condition"], row["amplitude_deg"]), []).append(row)
    summary = []
    for (condition, amplitude), group in groups.items():
        successes = sum(1 for row in group if _truthy(row[success_key]))
        low, high = wilson_interval(successes, len(group), confidence)
        forces = [float(row[force_key]) for row in group if row.get(force_key) is not None]
        forces = [f for f in forces if math.isfinite(f)]
        summary.append({"condition": condition, "amplitude_deg": amplitude, "n": len(group),
                        "successes": successes, "success_rate": successes / len(group), "ci_low": low,
                        "ci_high": high, "force_median_N": float(np.median(forces)) if forces else None,
                        "force_max_N": max(forces) if forces else None})
    return summary


def _truthy(value) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in {"true", "1", "yes"}
    return bool(value)


def write_csv(rows, path) -> Path:
    """Write a table (list of dicts) as CSV: the columns in order of first appearance, None as an empty field."""
    rows = list(rows)
    if not rows:
        raise ValueError("cannot write an empty table")
    columns = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _field(v) for k, v in row.items()})
    return path


def _field(value):
    value = _plain(value)
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # the shortest text that reads back to the same float
    return value


def _parse(text: str):
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_csv(path) -> list[dict]:
    """Read a table written by :func:`write_csv` (ints, floats, bools and None restored, the rest as strings)."""
    with Path(path).open(newline="") as handle:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def markdown_table(rows, columns: dict | None = None) -> str:
    """A table (list of dicts) as a Markdown table, for a notebook (``IPython.display.Markdown``).

    ``columns`` maps a key to its header, or to ``(header, format)`` with a :func:`format` spec (e.g. ``".1f"``,
    ``".0%"``); default: every key, as is.  Missing values and None print as ``–``.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("cannot format an empty table")
    if columns is None:
        columns = {k: k for row in rows for k in row}
    specs = {k: (v if isinstance(v, tuple) else (v, "")) for k, v in columns.items()}

    def cell(row, key):
        value = _plain(row.get(key))
        if value is None:
            return "–"
        spec = specs[key][1]
        try:
            return format(value, spec) if spec else str(value)
        except (TypeError, ValueError):
            return str(value)

    lines = ["| " + " | ".join(h for h, _ in specs.values()) + " |", "|" + "---|" * len(specs)]
    lines += ["| " + " | ".join(cell(row, k).replace("|", "\\|") for k in specs) + " |" for row in rows]
    return "\n".join(lines)
