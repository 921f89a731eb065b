"""The notebook runner and its switches: a copy of the repository runs its own code into its own folders, FAST
figures never land in ``figures/``, progress and the idle-kernel watchdog, ``live_kernel``, quiet imports, and the
numbers files (record, claim, compare, ``figures --check``)."""

import json
import os
import shutil
import subprocess
import sys
import time
import types
from pathlib import Path

import nbformat
import pytest

from pitrepro import config
from pitrepro.build import numbers
from pitrepro.build.notebooks import _Progress, kernel_environment, run_notebook

pytestmark = pytest.mark.slow  # closed-loop trials, notebooks or a browser: not in the quick tier

ROOT = config.REPO_ROOT

PROBE = '''# %%
import os
import matplotlib.pyplot as plt
import pitrepro
from pitrepro import config
from pitrepro.build import numbers
from pitrepro.plots import save_figure

numbers.start()
fig, ax = plt.subplots()
ax.plot([0, 1], [0, 1])
print("PITREPRO", pitrepro.__file__)
print("FIGURE", save_figure(fig, "probe"))
numbers.record("probe.value", float(os.environ.get("PROBE_VALUE", "1.5")), tol=0.1)
'''


def _clean_env(**extra):
    """This environment without pitrepro's switches and pytest's own variables (a process a test starts stands
    for a user's: a pytest process's environment marks its kernels as batch runs, :func:`config.live_kernel`)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PITREPRO_", "PYTEST_"))}
    env.update(extra)
    return env


def test_a_copy_of_the_repo_runs_its_own_code_and_writes_into_its_own_folders(tmp_path):
    copy = tmp_path / "second clone"
    shutil.copytree(ROOT / "pitrepro", copy / "pitrepro", ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "notebooks").mkdir()
    (copy / "notebooks" / "99_probe.py").write_text(PROBE)
    before = set((ROOT / "figures").glob("*")) | set((ROOT / "build").glob("figures-fast/*"))
    # python -m from the copy imports the copy's package: the runner's checkout is the copy
    result = subprocess.run([sys.executable, "-m", "pitrepro", "figures", "--fast", "--only", "99"],
                            cwd=copy, env=_clean_env(), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    executed = nbformat.read(copy / "build" / "notebooks" / "99_probe.ipynb", as_version=4)
    text = "".join(o.get("text", "") for c in executed.cells for o in c.get("outputs", []))
    assert f"PITREPRO {copy / 'pitrepro' / '__init__.py'}" in text
    assert (copy / "build" / "figures-fast" / "probe.png").exists()
    assert f"FIGURE {copy / 'build' / 'figures-fast' / 'probe.png'}" in text
    assert json.loads((copy / "build" / "figures-fast" / "numbers" / "99_probe.json").read_text())["mode"] == "fast"
    assert not (copy / "figures").exists()  # a FAST run never writes the published folder
    after = set((ROOT / "figures").glob("*")) | set((ROOT / "build").glob("figures-fast/*"))
    assert after == before  # nothing landed in the checkout that holds this test
    assert "cell 1/1 done" in result.stderr  # per-cell progress on the terminal
    assert "without encryption" not in result.stderr


def test_kernel_environment_puts_this_checkout_first_and_marks_the_batch_run(monkeypatch):
    monkeypatch.delenv("PITREPRO_FIGURES", raising=False)
    env = kernel_environment(True, "01_x", base={"PYTHONPATH": f"/elsewhere{os.pathsep}{ROOT}"})
    assert env["PYTHONPATH"].split(os.pathsep) == [str(ROOT), "/elsewhere"]
    assert env["PITREPRO_BATCH"] == "1" and env["PITREPRO_FAST"] == "1" and env["PITREPRO_NOTEBOOK"] == "01_x"
    assert Path(env["PITREPRO_FIGURES"]) == ROOT / "build" / "figures-fast"
    assert Path(kernel_environment(False, "01_x", base={})["PITREPRO_FIGURES"]) == ROOT / "figures"
    assert kernel_environment(False, "01_x", base={"PITREPRO_FIGURES": "/tmp/x"})["PITREPRO_FIGURES"] == "/tmp/x"


def test_fast_figures_go_to_build_never_to_figures(monkeypatch, tmp_path):
    monkeypatch.delenv("PITREPRO_FIGURES", raising=False)
    monkeypatch.setenv("PITREPRO_FAST", "1")
    assert config.default_figures_dir() == ROOT / "build" / "figures-fast"
    monkeypatch.setenv("PITREPRO_FAST", "0")
    assert config.default_figures_dir() == ROOT / "figures"
    monkeypatch.setenv("PITREPRO_FIGURES", str(tmp_path / "elsewhere"))
    assert config.figures_dir() == tmp_path / "elsewhere" and config.figures_dir().is_dir()
    assert config.numbers_dir() == tmp_path / "elsewhere" / "numbers"


def test_fast_figures_carry_a_visible_stamp(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    monkeypatch.setenv("PITREPRO_FAST", "0")
    config.stamp_fast(fig)
    assert not fig.texts
    monkeypatch.setenv("PITREPRO_FAST", "1")
    config.stamp_fast(fig)
    config.stamp_fast(fig)  # idempotent
    assert [t.get_text() for t in fig.texts] == ["FAST run, not a published figure"]
    plt.close(fig)


class _FakeShell:
    pass


def test_live_kernel_rule(monkeypatch):
    import IPython

    zmq_shell = type("ZMQInteractiveShell", (), {})()
    monkeypatch.setattr(IPython, "get_ipython", lambda: zmq_shell)
    for name in ("PITREPRO_FAST", "PITREPRO_BATCH"):
        monkeypatch.delenv(name, raising=False)
    sleeper = subprocess.Popen(["sleep", "30"], env=_clean_env())  # a launcher that is no batch executor (jupyter-lab)
    try:
        monkeypatch.setenv("JPY_PARENT_PID", str(sleeper.pid))
        assert config.live_kernel()
        monkeypatch.setenv("PITREPRO_BATCH", "1")
        assert not config.live_kernel()
        monkeypatch.delenv("PITREPRO_BATCH")
        monkeypatch.setenv("PITREPRO_FAST", "1")
        assert not config.live_kernel()
        monkeypatch.delenv("PITREPRO_FAST")
        # started by pytest: a batch executor (a launcher named pytest, since this test's own process may be a
        # pytest-xdist worker, whose command line is execnet's)
        batch = subprocess.Popen(["bash", "-c", "exec -a pytest sleep 30"])
        try:
            cmdline = Path(f"/proc/{batch.pid}/cmdline")
            for _ in range(200):  # until bash has exec'd
                if cmdline.read_bytes().startswith(b"pytest\0"):
                    break
                time.sleep(0.01)
            monkeypatch.setenv("JPY_PARENT_PID", str(batch.pid))
            assert not config.live_kernel()
        finally:
            batch.kill()
            batch.wait()
        monkeypatch.setattr(IPython, "get_ipython", lambda: _FakeShell())  # a terminal IPython, no front end
        monkeypatch.setenv("JPY_PARENT_PID", str(sleeper.pid))
        assert not config.live_kernel()
    finally:
        sleeper.kill()
        sleeper.wait()


def test_import_quietly_silences_pybullets_build_time_line():
    code = "from pitrepro.config import import_quietly; import_quietly('pybullet'); import sys; print('after')"
    quiet = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_clean_env())
    loud = subprocess.run([sys.executable, "-c", "import pybullet"], capture_output=True, text=True)
    assert "build time" in loud.stdout + loud.stderr  # the control: pybullet does print it
    assert quiet.returncode == 0 and quiet.stdout == "after\n" and "build time" not in quiet.stderr


def test_progress_reports_a_running_cell_and_an_idle_kernel_with_a_pending_cell(tmp_path):
    slow = tmp_path / "97_slow.py"
    slow.write_text("# %%\nx = 1\n\n# %%\nimport time\ntime.sleep(3)\n")
    log = tmp_path / "progress.txt"
    with open(log, "w") as stream:
        notebook = types.SimpleNamespace(cells=[types.SimpleNamespace(cell_type="code", source="x = 1")])
        with _Progress("97_fake", notebook, report_every=0.2, stream=stream) as tracker:
            tracker.on_cell_execute(cell=notebook.cells[0], cell_index=0)
            tracker.on_message({"msg_type": "status", "content": {"execution_state": "idle"}}, 0)
            time.sleep(1.0)
    assert "WARNING 97_fake: cell 1/1: kernel idle for" in log.read_text()

    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        run_notebook(str(slow), output_dir=tmp_path, report_every=1.0)
    assert "97_slow: cell 2/2 still running" in err.getvalue()
    assert "97_slow: cell 2/2 done in" in err.getvalue()


def test_run_notebook_rejects_bad_arguments():
    with pytest.raises(ValueError, match="timeout"):
        run_notebook("01", timeout=0)
    with pytest.raises(ValueError, match="report_every"):
        run_notebook("01", report_every=-1)


# ------------------------------------------------------------------------------------------- numbers files


def _record_sample(folder, mode_fast, monkeypatch, value=9.0):
    monkeypatch.setenv("PITREPRO_FAST", "1" if mode_fast else "0")
    numbers.start("42_sample", folder=folder)
    numbers.record("force.peak_N", value, tol=0.5, unit="N")
    numbers.record("rate", 0.8, rel=0.1)
    numbers.record("errors_mm", [1.0, 2.0], tol=0.01, quiet=True)
    numbers.record("reached", True)
    numbers.claim("the peak is positive", value > 0)
    return numbers.load(folder / "42_sample.json")


def test_numbers_compare_names_the_number_that_left_its_tolerance(tmp_path, monkeypatch, capsys):
    old = _record_sample(tmp_path / "a", False, monkeypatch)
    assert "force.peak_N = 9 N" in capsys.readouterr().out  # printed, so the prose number is visibly computed
    assert numbers.compare(old, _record_sample(tmp_path / "b", False, monkeypatch, value=9.4)) == []
    failures = numbers.compare(old, _record_sample(tmp_path / "c", False, monkeypatch, value=9.6))
    assert len(failures) == 1 and "42_sample: force.peak_N: committed 9 N, now 9.6 N" in failures[0]
    fast = _record_sample(tmp_path / "d", True, monkeypatch)
    assert "fast" in numbers.compare(old, fast)[0]
    changed = json.loads(json.dumps(old))
    changed["numbers"]["reached"]["value"] = False
    changed["numbers"]["errors_mm"]["value"] = [1.0, 2.5]
    del changed["numbers"]["rate"]
    changed["numbers"]["extra"] = {"value": 1.0, "tol": 0.1, "rel": None, "unit": ""}
    messages = "\n".join(numbers.compare(old, changed))
    assert "reached: committed True, now False" in messages
    assert "errors_mm[1]" in messages and "errors_mm[0]" not in messages
    assert "rate: missing" in messages and "extra: new number" in messages


def test_numbers_reject_bad_input(tmp_path, monkeypatch):
    monkeypatch.setenv("PITREPRO_FAST", "0")
    numbers.start("43_bad", folder=tmp_path)
    for kwargs, match in [({"name": "x", "value": float("nan"), "tol": 1}, "not finite"),
                          ({"name": "x", "value": 1.0}, "needs a tolerance"),
                          ({"name": "x", "value": 1.0, "tol": -1}, ">= 0"),
                          ({"name": "x", "value": True, "tol": 1}, "no tolerance"),
                          ({"name": "", "value": 1.0, "tol": 1}, "plain label"),
                          ({"name": "x", "value": "a", "tol": 1}, "real number"),
                          ({"name": "x", "value": [[1.0]], "tol": 1}, "real number|flat")]:
        with pytest.raises(ValueError, match=match):
            numbers.record(**kwargs)
    numbers.record("x", 1.0, tol=1)
    with pytest.raises(ValueError, match="twice"):
        numbers.record("x", 2.0, tol=1)
    with pytest.raises(numbers.ClaimError, match="one is two"):
        numbers.claim("one is two", 1 == 2)
    assert numbers.load(tmp_path / "43_bad.json")["claims"] == [{"text": "one is two", "holds": False}]
    with pytest.raises(ValueError, match="plain file stem"):
        numbers.start("../escape")
    (tmp_path / "junk.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a numbers file"):
        numbers.load(tmp_path / "junk.json")


def test_numbers_command_line_compares_two_folders(tmp_path, monkeypatch):
    _record_sample(tmp_path / "ref", False, monkeypatch)
    _record_sample(tmp_path / "new", False, monkeypatch, value=20.0)
    command = [sys.executable, "-m", "pitrepro.build.numbers", str(tmp_path / "ref")]
    result = subprocess.run(command + [str(tmp_path / "new")],
                            capture_output=True, text=True)
    assert result.returncode == 1 and "force.peak_N" in result.stderr
    same = subprocess.run(command + [str(tmp_path / "ref")],
                          capture_output=True, text=True)
    assert same.returncode == 0


def test_figures_check_fails_naming_a_changed_number(tmp_path):
    probe = tmp_path / "96_numbers.py"
    probe.write_text(PROBE)
    env = _clean_env(PITREPRO_FIGURES=str(tmp_path / "figs"))

    def figures(value):
        return subprocess.run([sys.executable, "-m", "pitrepro", "figures", "--fast", "--check", "--only", str(probe)],
                              cwd=ROOT, env={**env, "PROBE_VALUE": value}, capture_output=True, text=True,
                              timeout=600)

    first = figures("1.5")
    assert first.returncode == 1 and "no committed numbers file" in first.stderr
    assert figures("1.55").returncode == 0  # within tol=0.1
    changed = figures("2.0")
    assert changed.returncode == 1
    assert "NUMBER CHANGED 96_numbers: probe.value: committed 1.55" in changed.stderr


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_kernel_is_true_in_a_kernel_of_a_jupyter_server(tmp_path):
    """The positive branch for real: a kernel that a Jupyter server starts (as JupyterLab does) sees sliders; the
    same check in a kernel that nbclient starts (a batch run) does not."""
    import urllib.request

    from jupyter_client import BlockingKernelClient

    port, token = _free_port(), "pitrepro-test"
    runtime = tmp_path / "runtime"
    env = _clean_env(JUPYTER_RUNTIME_DIR=str(runtime), PYTHONPATH=str(ROOT))
    server = subprocess.Popen([sys.executable, "-m", "jupyter_server", "--no-browser", f"--port={port}",
                               "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
                               f"--ServerApp.root_dir={tmp_path}"] + (["--allow-root"] if os.geteuid() == 0 else []),
                              env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}/api"
    headers = {"Authorization": f"token {token}"}

    def call(path, data=None):
        request = urllib.request.Request(base + path, data=data, headers=headers, method="POST" if data else "GET")
        with urllib.request.urlopen(request, timeout=10) as response:
            return json.loads(response.read())

    client = None
    try:
        for _ in range(300):
            try:
                call("/status")
                break
            except OSError:
                assert server.poll() is None, "jupyter_server exited"
                time.sleep(0.1)
        kernel = call("/kernels", data=json.dumps({"name": "python3"}).encode())
        client = BlockingKernelClient(connection_file=str(runtime / f"kernel-{kernel['id']}.json"))
        client.load_connection_file()
        client.start_channels()
        client.wait_for_ready(timeout=60)
        printed = []
        reply = client.execute_interactive(
            "from pitrepro import config; print('LIVE', config.live_kernel(), config.__file__)", timeout=60,
            output_hook=lambda msg: printed.append(msg["content"].get("text", "")))
        assert reply["content"]["status"] == "ok"
        line = "".join(printed).strip()
        assert line.startswith("LIVE True"), line
        assert str(ROOT) in line
    finally:
        if client is not None:
            client.stop_channels()
        server.terminate()
        server.wait(timeout=30)

    # the same cell executed by nbclient (a batch executor) does not see a live kernel
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(
        "from pitrepro import config; print('LIVE', config.live_kernel())")])
    from nbclient import NotebookClient

    NotebookClient(nb, kernel_name="python3", timeout=60).execute(env=_clean_env(PYTHONPATH=str(ROOT)))
    assert nb.cells[0].outputs[0]["text"].startswith("LIVE False")
