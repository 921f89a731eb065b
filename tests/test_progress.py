"""Progress bars (:mod:`pitrepro.progress`) and what the notebook runner keeps of them, and the run times it
records for the notebooks' first cells (:mod:`pitrepro.build.notebooks`)."""

import json
import shutil
import subprocess
import sys
import time

import nbformat
import pytest

from pitrepro import progress
from pitrepro.build.notebooks import RUN_TIMES, _last_bar, clean_outputs, record_run_time, run_time_text
from pitrepro.config import REPO_ROOT


def _loop(n, pause, **options):
    for _ in progress.bar(range(n), desc="probe", unit="step", **options):
        time.sleep(pause)


def test_a_text_bar_off_a_terminal_is_redrawn_sparsely_and_ends_complete(monkeypatch, capsys):
    monkeypatch.setenv("PITREPRO_BATCH", "1")
    monkeypatch.setattr(progress, "DELAY", 0.0)
    monkeypatch.setattr(progress, "BATCH_INTERVAL", 0.25)
    _loop(40, 0.025)  # about 1 s: at most one redraw per 0.25 s, whatever the 40 steps
    err = capsys.readouterr().err
    states = [s for s in err.split("\r") if s.strip()]
    assert 2 <= len(states) <= 1.0 / 0.25 + 3, states
    assert "100%" in states[-1] and "40/40" in states[-1] and "step" in states[-1]
    assert "<" in states[1]  # the ETA: "[elapsed<remaining, rate]"


def test_a_short_loop_and_a_disabled_bar_print_nothing(monkeypatch, capsys):
    monkeypatch.setenv("PITREPRO_BATCH", "1")
    _loop(5, 0.01)  # well under DELAY
    monkeypatch.setattr(progress, "DELAY", 0.0)
    _loop(5, 0.01, enabled=False)
    assert capsys.readouterr().err == ""


def test_no_notebook_bar_outside_a_live_front_end(monkeypatch):
    monkeypatch.delenv("PITREPRO_BATCH", raising=False)
    assert not progress.front_end()  # pytest is no Jupyter kernel
    monkeypatch.setenv("PITREPRO_BATCH", "1")
    assert not progress.front_end()
    bar = progress.bar(total=3)
    assert type(bar).__module__ == "tqdm.std"
    bar.close()
    with pytest.raises(ValueError, match="total"):
        progress.bar(total=-1)


def test_the_runner_keeps_a_bars_last_state_and_the_order_of_outputs():
    outputs = [{"output_type": "stream", "name": "stdout", "text": "before\n"},
               {"output_type": "stream", "name": "stderr", "text": "\rprobe:  10%|#  | 1/10"},
               {"output_type": "stream", "name": "stderr", "text": "\rprobe:  50%|## | 5/10"},
               {"output_type": "stream", "name": "stderr", "text": "\rprobe: 100%|###| 10/10\n"},
               {"output_type": "display_data", "data": {"text/plain": "figure"}},
               {"output_type": "stream", "name": "stdout", "text": "pybullet build time: now\nafter\n"}]
    kept = clean_outputs(outputs)
    assert [o["output_type"] for o in kept] == ["stream", "stream", "display_data", "stream"]
    assert kept[1]["text"] == "probe: 100%|###| 10/10\n"
    assert kept[0]["text"] == "before\n" and kept[3]["text"] == "after\n"
    # the runner's still-running line repeats the latest state of a bar, not other text on standard error
    assert _last_bar("\rprobe:  10%|#  | 1/10\rprobe:  50%|## | 5/10") == "probe:  50%|## | 5/10"
    assert _last_bar("a warning\n") == ""


def test_run_times_keep_both_modes_and_a_full_run_takes_the_latest_fast_one(tmp_path):
    full, fast = tmp_path / "figures", tmp_path / "figures-fast"
    assert "not measured yet" in run_time_text("01_probe", full / RUN_TIMES)
    record_run_time("01_probe", True, 12.34, fast)
    assert not (full / RUN_TIMES).exists()  # a FAST run writes its own folder only
    record_run_time("01_probe", False, 125.0, full, fast_folder=fast)
    entry = json.loads((full / RUN_TIMES).read_text())["01_probe"]
    assert entry["full"]["seconds"] == 125.0 and entry["fast"]["seconds"] == 12.3
    text = run_time_text("01_probe", full / RUN_TIMES)
    assert "full mode 2 min 05 s" in text and "PITREPRO_FAST=1 12 s" in text
    assert "not measured" in run_time_text("02_other", full / RUN_TIMES)
    with pytest.raises(ValueError, match="seconds"):
        record_run_time("01_probe", False, -1.0, full)


PROBE = '''# %%
import time
from pitrepro import progress
progress.DELAY, progress.BATCH_INTERVAL = 0.0, 0.3
print("first")
for _ in progress.bar(range(30), desc="probe loop", unit="step"):
    time.sleep(0.05)
print("last")
'''


@pytest.mark.slow  # a kernel
def test_an_executed_notebook_holds_one_bar_line_and_its_run_time_is_recorded(tmp_path):
    copy = tmp_path / "clone"
    shutil.copytree(REPO_ROOT / "pitrepro", copy / "pitrepro", ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "notebooks").mkdir()
    (copy / "notebooks" / "98_bar.py").write_text(PROBE)
    env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("PITREPRO_")}
    result = subprocess.run([sys.executable, "-m", "pitrepro", "figures", "--fast", "--only", "98", "--no-site"],
                            cwd=copy, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    executed = nbformat.read(copy / "build" / "notebooks" / "98_bar.ipynb", as_version=4)
    streams = [o for o in executed.cells[0].outputs if o.output_type == "stream"]
    bars = [o.text for o in streams if o.name == "stderr"]
    assert len(bars) == 1 and len(bars[0].strip().splitlines()) == 1 and "\r" not in bars[0], bars
    assert "100%" in bars[0] and "30/30" in bars[0]
    assert "first" in streams[0].text and "last" in streams[-1].text
    times = json.loads((copy / "build" / "figures-fast" / RUN_TIMES).read_text())
    assert times["98_bar"]["fast"]["seconds"] >= 30 * 0.05
    assert not (copy / "figures").exists()
