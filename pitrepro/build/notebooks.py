"""Execute the jupytext notebooks (``notebooks/NN_name.py``, percent format) with nbclient.

The ``.py`` files are the only source; executed ``.ipynb`` files are build output written to
``build/notebooks/`` (not committed), so that a reader can open them with all outputs, including the static
Meshcat scenes.

The runner never waits silently and never runs another checkout's code:

- every kernel it starts gets ``PITREPRO_BATCH=1`` (so :func:`pitrepro.config.live_kernel` is False and the
  notebooks show static outputs, no widgets), ``PITREPRO_FAST``, ``PITREPRO_FIGURES`` (``figures/`` of *this*
  checkout, or ``build/figures-fast/`` in FAST mode) and this checkout's root first on ``PYTHONPATH``, so the
  kernel imports the ``pitrepro`` next to the notebooks it runs;
- it prints one line per code cell (``notebook: cell i/n ... s``), a line every ``report_every`` seconds while a
  cell runs, and a warning naming the cell when the kernel has gone idle but the cell's reply has not arrived
  (the state a stalled run is in), long before the cell timeout;
- it starts the kernel with CurveZMQ transport encryption when pyzmq and the kernelspec support it (ipykernel's
  own kernelspec declares it; IPC sockets would do too, but did not start under nbclient here), so ipykernel's "running over TCP without encryption" warning does not appear,
  and it drops pybullet's ``pybullet build time: ...`` line from cell outputs;
- a progress bar printed by a cell (:mod:`pitrepro.progress`, a text bar in batch) is kept at its last state in
  the cell's output, and repeated on the runner's "still running" lines.

Run times: after a notebook ran to its end, its wall time is written to :data:`RUN_TIMES`: for a full run in
the run's figures folder (``figures/``, committed), for a FAST run always in ``build/figures-fast/`` (never
``figures/``; also when the figures go elsewhere, as in the notebook tests). A full run copies the latest FAST
measurement of that notebook from there into its own file, so that ``figures/run_times.json`` holds both
modes as measured on one machine (CI runs the tests, FAST, before the figures). The first cell of every
notebook prints them (:func:`print_run_times`).
"""

import datetime
import json
import os
import re
import sys
import threading
import time
from pathlib import Path

from pitrepro.config import REPO_ROOT, default_figures_dir, notebooks_dir

#: Lines removed from the stream outputs of executed cells (printed from C by pybullet at import).
NOISE_LINES = re.compile(r"^pybullet build time: .*\n?", re.MULTILINE)
#: Text a carriage return overwrites (a progress bar's earlier states): up to a ``\r`` not ending the line.
OVERWRITTEN = re.compile(r"[^\n]*\r(?=[^\n])")
#: File of the measured run times, in the figures folder of a run.
RUN_TIMES = "run_times.json"


class NotebookError(RuntimeError):
    """A notebook cell raised; the message names the notebook, the cell and the cell's error."""


def list_notebooks() -> list[Path]:
    """All notebook sources ``notebooks/NN_*.py`` in number order."""
    return sorted(p for p in notebooks_dir().glob("[0-9][0-9]_*.py"))


def find_notebook(name: str) -> Path:
    """Resolve ``name`` (``"01"``, ``"01_pose_invariant_representation"`` or a path) to a notebook source."""
    candidate = Path(name)
    if candidate.suffix == ".py" and candidate.exists():
        return candidate.resolve()
    stem = candidate.stem if candidate.suffix == ".py" else name
    matches = [p for p in list_notebooks() if p.stem == stem or p.stem.split("_", 1)[0] == stem]
    if len(matches) != 1:
        known = ", ".join(p.stem for p in list_notebooks())
        raise ValueError(f"no unique notebook matches {name!r}; known notebooks: {known}")
    return matches[0]


def kernel_environment(fast: bool, notebook: str, base: dict | None = None) -> dict[str, str]:
    """Environment of a kernel started by the runner for ``notebook`` (see the module docstring).

    ``base`` defaults to ``os.environ``; an explicit ``PITREPRO_FIGURES`` in it is kept.
    """
    env = dict(os.environ if base is None else base)
    env["PITREPRO_FAST"] = "1" if fast else "0"
    env["PITREPRO_BATCH"] = "1"
    env["PITREPRO_NOTEBOOK"] = notebook
    if not env.get("PITREPRO_FIGURES", "").strip():
        env["PITREPRO_FIGURES"] = str(default_figures_dir(fast))
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and Path(p).resolve() != REPO_ROOT]
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *paths])
    return env


def _encrypt(km) -> None:
    """Ask ``km`` to encrypt its kernel's sockets (CurveZMQ) when pyzmq and the kernelspec support it."""
    import zmq

    metadata = getattr(km.kernel_spec, "metadata", {}) or {}
    supported = metadata.get("supported_encryption") or []
    supported = [supported] if isinstance(supported, str) else supported
    if zmq.has("curve") and "curve" in {str(s).lower() for s in supported}:
        km.transport_encryption = "auto"


class _Progress:
    """Per-cell progress lines and a watchdog thread for one notebook run (state shared with nbclient hooks)."""

    def __init__(self, name: str, notebook, report_every: float, stream):
        self.name = name
        self.code_cells = [i for i, c in enumerate(notebook.cells) if c.cell_type == "code" and c.source.strip()]
        self.number = {cell_index: k + 1 for k, cell_index in enumerate(self.code_cells)}
        self.report_every = report_every
        self.stream = stream
        self.lock = threading.Lock()
        self.start = time.monotonic()
        self.cell_index = None
        self.cell_start = 0.0
        self.idle_since = None
        self.last_report = 0.0
        self.bar = ""  # the last state of a progress bar printed by the running cell
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._watch, name=f"watchdog {name}", daemon=True)

    def label(self, cell_index) -> str:
        return f"{self.name}: cell {self.number.get(cell_index, '?')}/{len(self.code_cells)}"

    def say(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def on_cell_execute(self, cell, cell_index, **_):
        with self.lock:
            self.cell_index, self.cell_start, self.idle_since = cell_index, time.monotonic(), None
            self.last_report, self.bar = self.cell_start, ""

    def on_cell_executed(self, cell, cell_index, execute_reply=None, **_):
        now = time.monotonic()
        with self.lock:
            self.cell_index = None
        status = (execute_reply or {}).get("content", {}).get("status", "ok")
        cell["outputs"] = clean_outputs(cell.get("outputs", []))
        self.say(f"  {self.label(cell_index)} {'done' if status == 'ok' else status} in "
                 f"{now - self.cell_start:.1f} s (elapsed {now - self.start:.0f} s)  {_first_line(cell.source)}")

    def on_message(self, msg, cell_index):
        if msg.get("msg_type") == "stream" and msg["content"].get("name") == "stderr":
            bar = _last_bar(msg["content"].get("text", ""))
            if bar:
                with self.lock:
                    if cell_index == self.cell_index:
                        self.bar = bar
        if msg.get("msg_type") == "status":
            with self.lock:
                if cell_index == self.cell_index:
                    idle = msg["content"].get("execution_state") == "idle"
                    self.idle_since = time.monotonic() if idle else None

    def _watch(self):
        while not self.stop.wait(min(1.0, self.report_every / 4)):
            with self.lock:
                if self.cell_index is None:
                    continue
                now = time.monotonic()
                if now - self.last_report < self.report_every:
                    continue
                self.last_report = now
                label, running, idle_since = self.label(self.cell_index), now - self.cell_start, self.idle_since
                bar = self.bar
            if idle_since is not None:
                self.say(f"  WARNING {label}: kernel idle for {now - idle_since:.0f} s but the cell has not "
                         f"completed (no execute reply); waiting until the cell timeout")
            else:
                self.say(f"  ... {label} still running ({running:.0f} s)" + (f"  {bar}" if bar else ""))

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5)


def clean_outputs(outputs: list) -> list:
    """A cell's outputs as the executed notebook keeps them: adjacent stream outputs of one stream merged, the
    text a carriage return overwrote dropped (a progress bar keeps its last state), :data:`NOISE_LINES`
    removed, and empty streams left out (on standard error also blank ones: a bar's closing newline arrives
    apart from it). Other outputs and their order are kept."""
    merged = []
    for output in outputs:
        if output.get("output_type") == "stream" and merged and merged[-1].get("output_type") == "stream" \
                and merged[-1].get("name") == output.get("name"):
            merged[-1]["text"] += output["text"]
        else:
            merged.append(output)
    for output in merged:
        if output.get("output_type") == "stream":
            output["text"] = NOISE_LINES.sub("", OVERWRITTEN.sub("", output["text"]))
    return [o for o in merged if o.get("output_type") != "stream" or o["text"].strip()
            or (o["text"] and o.get("name") != "stderr")]


def _last_bar(text: str) -> str:
    """The last progress-bar state (text after a carriage return) in a chunk of standard error, or ``""``."""
    states = [s.strip() for s in re.split(r"[\r\n]", text) if s.strip()]
    return states[-1] if "\r" in text and states else ""


def _first_line(source: str, width: int = 60) -> str:
    line = next((s.strip() for s in source.splitlines() if s.strip() and not s.strip().startswith("#")), "")
    return line if len(line) <= width else line[: width - 3] + "..."


def run_notebook(name: str, fast: bool = True, timeout: int | None = None, output_dir: Path | None = None,
                 progress: bool = True, report_every: float = 30.0) -> Path:
    """Execute one notebook top to bottom and write the executed ``.ipynb``; return its path.

    Parameters
    ----------
    name : str
        Notebook name, number prefix (``"01"``) or path of the jupytext source.
    fast : bool
        Run with ``PITREPRO_FAST=1`` (short loops; figures to ``build/figures-fast/``) when True.
    timeout : int, optional
        Seconds one cell may take before the run fails (default 600 in FAST mode, 3600 otherwise), so that a
        hung kernel fails the run instead of stalling CI.
    output_dir : Path, optional
        Where the executed notebook goes (default ``build/notebooks``).
    progress : bool
        Print progress lines on standard error: one per code cell, one every ``report_every`` seconds while a
        cell runs, and a warning naming the cell when the kernel is idle but the cell has not completed.
        A run that ends without error records its wall time (:func:`record_run_time`).
    report_every : float
        Seconds between the "still running" / "kernel idle" lines of one cell (> 0).

    Raises
    ------
    NotebookError
        When a cell raises (the message holds the cell source and its traceback), or the kernel dies or a cell
        times out.
    ValueError
        When ``timeout`` or ``report_every`` is not positive, or ``name`` matches no notebook.
    """
    import jupytext
    import nbclient
    import nbformat
    from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be > 0 seconds, got {timeout!r}")
    if not report_every > 0:
        raise ValueError(f"report_every must be > 0 seconds, got {report_every!r}")
    source = find_notebook(name)
    notebook = jupytext.read(source)
    output_dir = Path(output_dir or REPO_ROOT / "build" / "notebooks")
    output_dir.mkdir(parents=True, exist_ok=True)
    target = output_dir / f"{source.stem}.ipynb"
    if timeout is None:
        timeout = 600 if fast else 3600
    tracker = _Progress(source.stem, notebook, report_every, sys.stderr if progress else open(os.devnull, "w"))

    class Client(nbclient.NotebookClient):
        def create_kernel_manager(self):
            km = super().create_kernel_manager()
            _encrypt(km)
            return km

        def process_message(self, msg, cell, cell_index):
            tracker.on_message(msg, cell_index)
            return super().process_message(msg, cell, cell_index)

    client = Client(
        notebook, timeout=timeout, kernel_name="python3",
        resources={"metadata": {"path": str(source.parent)}},
        on_cell_execute=tracker.on_cell_execute, on_cell_executed=tracker.on_cell_executed,
    )
    env = kernel_environment(fast, source.stem)
    started = time.monotonic()
    try:
        with tracker:
            client.execute(env=env)
        record_run_time(source.stem, fast, time.monotonic() - started,
                        default_figures_dir(True) if fast else Path(env["PITREPRO_FIGURES"]))
    except CellExecutionError as error:
        raise NotebookError(f"notebook {source.name} failed:\n{error}") from None
    except (CellTimeoutError, DeadKernelError) as error:
        raise NotebookError(f"notebook {source.name} stopped: {type(error).__name__}: {error}") from None
    finally:
        nbformat.write(notebook, target)
        if not progress:
            tracker.stream.close()
    return target


def _read_run_times(path: Path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def record_run_time(notebook: str, fast: bool, seconds: float, folder: Path,
                    fast_folder: Path | None = None) -> Path:
    """Write the wall time of one complete run of ``notebook`` into ``folder / RUN_TIMES``; return the path.

    The file maps a notebook to its last measurement per mode, ``{"01_name": {"full": {"seconds": 71.0,
    "date": "2026-12-24", "cores": 2}, "fast": {...}}}``. A full run also takes the notebook's FAST entry from
    ``fast_folder`` (default: the FAST figures folder ``build/figures-fast/``) when there is one, so that the
    committed file holds the latest FAST run of the machine that made the figures.
    """
    if not (isinstance(seconds, (int, float)) and seconds >= 0):
        raise ValueError(f"seconds must be a number >= 0, got {seconds!r}")
    path = Path(folder) / RUN_TIMES
    times = _read_run_times(path)
    mode = "fast" if fast else "full"
    entry = times.setdefault(notebook, {})
    entry[mode] = {"seconds": round(float(seconds), 1), "date": datetime.date.today().isoformat(),
                   "cores": os.cpu_count()}
    fast_file = Path(fast_folder if fast_folder is not None else default_figures_dir(True)) / RUN_TIMES
    if not fast and fast_file.resolve() != path.resolve():
        measured = _read_run_times(fast_file).get(notebook, {}).get("fast")
        if measured:
            entry["fast"] = measured
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(dict(sorted(times.items())), indent=1) + "\n")
    return path


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds} s" if seconds < 60 else f"{seconds // 60} min {seconds % 60:02d} s"


def run_time_text(notebook: str, path: Path | None = None) -> str:
    """One sentence on how long ``notebook`` takes in full and in FAST mode, from the committed measurements
    (``figures/run_times.json``, or ``path``), or saying that a mode was not measured yet."""
    path = Path(path) if path is not None else default_figures_dir(False) / RUN_TIMES
    entry = _read_run_times(path).get(notebook, {})
    parts = []
    for mode, label in (("full", "full mode"), ("fast", "PITREPRO_FAST=1")):
        measured = entry.get(mode)
        if measured and isinstance(measured.get("seconds"), (int, float)):
            cores = f", {measured['cores']} cores" if measured.get("cores") else ""
            parts.append(f"{label} {_duration(measured['seconds'])} ({measured.get('date', '?')}{cores})")
        else:
            parts.append(f"{label}: not measured yet")
    try:
        shown = path.resolve().relative_to(REPO_ROOT)
    except ValueError:
        shown = path
    return f"Run time of this notebook, measured by the notebook runner ({shown}): " + "; ".join(parts) + "."


def print_run_times(notebook: str) -> None:
    """Print :func:`run_time_text` (the first cell of every notebook calls it)."""
    print(run_time_text(notebook))
