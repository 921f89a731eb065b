"""JupyterLab as the README starts it (``python -m pitrepro lab``), driven in headless Chromium.

In a copy of the checkout (its working tree, committed into a fresh git repository) the server runs with empty
user folders (``JUPYTER_CONFIG_DIR``, ``JUPYTER_DATA_DIR``), so nothing of the user's own settings can help; the
user data folder holds decoy kernelspecs, one of them named ``python3``. Every notebook is opened by a
double-click in the file browser and must open as a notebook with the environment's kernel; notebook
:data:`RUN_FULLY` is run cell by cell to the end (``PITREPRO_FAST=1``, as the kernel's environment), the others
are opened, their kernel started, and saved. After every save ``git status`` of the copy must be clean: the
committed headers are what jupytext writes from JupyterLab (``notebooks/jupytext.toml`` leaves out the version
numbers).

Uses the headless Chromium of ``test_site`` (Debian's ``chromium`` and the ``playwright`` Python package).
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from pitrepro import __main__ as cli
from pitrepro.build import lab as lab_module
from pitrepro.config import REPO_ROOT
from test_site import CHROMIUM_ARGS, _chromium, browser  # noqa: F401  (browser: the session's headless Chromium)


#: The notebook run to its end in the browser (the others are opened and saved: running all takes minutes).
RUN_FULLY = "01"
KERNEL = "Python 3 (ipykernel)"
SHOTS = REPO_ROOT / "build" / "test_lab"
#: The visible notebook in JupyterLab's main area (the hidden tabs carry lm-mod-hidden).
CURRENT = "#jp-main-dock-panel .jp-NotebookPanel:not(.lm-mod-hidden)"
#: JupyterLab's first start builds its settings and workspace in the empty user folders; the machine may be loaded.
START_TIMEOUT, UI_TIMEOUT, RUN_TIMEOUT = 120, 120_000, 900_000
#: test_site's flags with the network still off, except for the loopback address the server listens on.
LAB_CHROMIUM_ARGS = [arg + ", EXCLUDE 127.0.0.1" if arg.startswith("--host-resolver-rules=") else arg
                     for arg in CHROMIUM_ARGS]


def _git(cwd, *args) -> str:
    return subprocess.run(["git", "-c", "user.name=test", "-c", "user.email=test@localhost", *args], cwd=cwd,
                          check=True, capture_output=True, text=True).stdout


def _copy_checkout(target: Path) -> Path:
    """The working tree's files that git tracks or would track, copied to ``target`` and committed there."""
    listed = _git(REPO_ROOT, "ls-files", "-z", "--cached", "--others", "--exclude-standard").split("\0")
    for name in filter(None, listed):
        source = REPO_ROOT / name
        if source.is_file():  # a file deleted in the working tree is still listed as tracked
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target / name)
    _git(target, "init", "-q")
    _git(target, "add", "-A")
    _git(target, "commit", "-q", "-m", "copy of the working tree")
    assert _git(target, "status", "--porcelain", "--untracked-files=all") == ""
    return target


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str):
    with urllib.request.urlopen(url, timeout=10) as response:
        return json.loads(response.read())


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """``(base url, token, checkout copy)`` of a running ``python -m pitrepro lab``."""
    root = tmp_path_factory.mktemp("lab")
    checkout = _copy_checkout(root / "checkout")
    kernels = root / "user-data" / "kernels"
    for name in ("python3", "decoy"):
        (kernels / name).mkdir(parents=True)
        (kernels / name / "kernel.json").write_text(json.dumps(
            {"argv": ["/bin/false", "{connection_file}"], "display_name": f"Decoy {name}", "language": "python"}))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JUPYTER", "PITREPRO", "JPY_", "PYTEST_"))}
    env.update(JUPYTER_CONFIG_DIR=str(root / "user-config"), JUPYTER_DATA_DIR=str(root / "user-data"),
               JUPYTER_RUNTIME_DIR=str(root / "runtime"), IPYTHONDIR=str(root / "ipython"), PITREPRO_FAST="1")
    port, token = _free_port(), "pitrepro-test"
    log = open(root / "lab.log", "w")
    server = subprocess.Popen(
        [sys.executable, "-m", "pitrepro", "lab", "--no-browser", f"--port={port}", "--ServerApp.port_retries=0",
         f"--IdentityProvider.token={token}"], cwd=checkout, env=env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while True:
            assert server.poll() is None, f"JupyterLab exited:\n{(root / 'lab.log').read_text()[-3000:]}"
            try:
                _get(f"{base}/api/status?token={token}")
                break
            except OSError:
                assert time.monotonic() < deadline, f"JupyterLab did not start in {START_TIMEOUT} s"
                time.sleep(0.5)
        yield base, token, checkout
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        log.close()
        SHOTS.mkdir(parents=True, exist_ok=True)
        shutil.copy(root / "lab.log", SHOTS / "lab.log")


@pytest.mark.slow  # a JupyterLab server
def test_only_the_environments_kernel_is_offered(lab):
    base, token, _ = lab
    specs = _get(f"{base}/api/kernelspecs?token={token}")["kernelspecs"]
    assert set(specs) == {"python3"}
    spec = specs["python3"]["spec"]
    assert spec["display_name"] == KERNEL
    assert Path(spec["argv"][0]).resolve() == Path(sys.executable).resolve()


def _code_cells(source: Path) -> int:
    import jupytext

    return sum(1 for cell in jupytext.read(source).cells if cell.cell_type == "code" and cell.source.strip())


def _wait_saved(path: Path, before: float, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while path.stat().st_mtime_ns == before:
        assert time.monotonic() < deadline, f"{path.name} was not saved within {timeout} s"
        time.sleep(0.2)


def _open_by_double_click(page, name: str):
    page.locator(".jp-DirListing-item", has_text=name).first.dblclick()
    page.locator("#jp-main-dock-panel .lm-TabBar-tab.lm-mod-current", has_text=name).wait_for()
    opened = page.locator("#jp-main-dock-panel .jp-MainAreaWidget:not(.lm-mod-hidden)").first
    classes = opened.get_attribute("class").split()
    assert "jp-NotebookPanel" in classes, f"a double-click opened {name} as {classes}, not as a notebook"
    page.locator(CURRENT + " .jp-Toolbar-kernelName", has_text=KERNEL).wait_for()
    page.locator(CURRENT + ' .jp-Notebook-ExecutionIndicator[data-status="idle"]').wait_for()


def _run_all(page, name: str, expected: int) -> None:
    page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
    page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()
    prompts = CURRENT + " .jp-CodeCell .jp-InputPrompt"
    deadline = time.monotonic() + RUN_TIMEOUT / 1000
    while True:
        texts = [t.strip() for t in page.locator(prompts).all_text_contents()]
        numbered = [t for t in texts if t.startswith("[") and t[1:-2].isdigit()]
        busy = page.locator(CURRENT + ' .jp-Notebook-ExecutionIndicator[data-status="busy"]').count()
        if "[*]:" not in texts and not busy and len(numbered) >= 1:
            break
        assert time.monotonic() < deadline, f"{name} did not finish within {RUN_TIMEOUT / 1000:.0f} s"
        time.sleep(1.0)
    errors = page.locator(CURRENT + " .jp-OutputArea-output", has_text="Traceback").all_text_contents()
    assert not errors, f"{name} raised: {errors[0][:2000]}"
    # Run All stops at the first error: every non-empty code cell carries its execution number
    assert len(numbered) == expected, f"{name}: {len(numbered)} of {expected} code cells ran ({texts})"


@pytest.fixture(scope="module")
def lab_browser(browser):  # noqa: F811
    """A second Chromium of the session's playwright, with :data:`LAB_CHROMIUM_ARGS`."""
    lab_browser = browser.browser_type.launch(executable_path=_chromium(), headless=True, args=LAB_CHROMIUM_ARGS)
    yield lab_browser
    lab_browser.close()


def _screenshot(page, path: Path) -> None:
    """A screenshot for the reader of a failure; a browser that cannot take one does not fail the test."""
    try:
        page.screenshot(path=str(path), timeout=30_000)
    except Exception as error:  # noqa: BLE001  (playwright raises its own Error for a refused capture)
        print(f"no screenshot {path.name}: {error}")


@pytest.mark.slow  # a JupyterLab server, a browser and a notebook run
@pytest.mark.xdist_group("browser")  # beside test_site's Chromium, on one worker
@pytest.mark.skipif(os.environ.get("PITREPRO_LAB_BROWSER_TEST") != "1",
                    reason="JupyterLab driven by Chromium: set PITREPRO_LAB_BROWSER_TEST=1 (it can take many minutes on a loaded 2-core machine)")
def test_notebooks_open_with_a_double_click_run_and_save_clean(lab, lab_browser):
    base, token, checkout = lab
    notebooks = sorted((checkout / "notebooks").glob("[0-9][0-9]_*.py"))
    assert notebooks
    context = lab_browser.new_context(viewport={"width": 1400, "height": 1000})
    context.set_default_timeout(UI_TIMEOUT)
    page = context.new_page()
    SHOTS.mkdir(parents=True, exist_ok=True)
    try:
        page.goto(f"{base}/lab?token={token}")
        page.locator(".jp-DirListing-item", has_text="notebooks").first.dblclick()
        page.locator(".jp-DirListing-item", has_text=notebooks[0].name).first.wait_for()
        for path in notebooks:
            before = path.stat().st_mtime_ns
            _open_by_double_click(page, path.name)
            if path.name.startswith(RUN_FULLY + "_"):
                _run_all(page, path.name, _code_cells(path))
            page.locator(CURRENT + " .jp-Notebook").click(position={"x": 5, "y": 5})
            page.keyboard.press("Control+s")
            _wait_saved(path, before)
            _screenshot(page, SHOTS / f"{path.stem}.png")
            status = _git(checkout, "status", "--porcelain", "--untracked-files=all")
            assert status == "", f"after saving {path.name}:\n{status}{_git(checkout, 'diff')[:3000]}"
    except Exception:
        _screenshot(page, SHOTS / "failure.png")
        raise
    finally:
        context.close()


def test_lab_command_passes_options_on_and_allows_root_only_as_root(monkeypatch):
    seen = []
    monkeypatch.setattr(lab_module, "run", lambda args: seen.append(args.lab_options) or 0)
    assert cli.main(["lab", "--port", "8890", "--no-browser", "--ServerApp.port_retries=0"]) == 0
    assert seen == [["--port", "8890", "--no-browser", "--ServerApp.port_retries=0"]]
    as_root, as_user = lab_module.lab_command(seen[0], as_root=True), lab_module.lab_command(seen[0], as_root=False)
    assert as_root[:3] == [sys.executable, "-m", "jupyterlab"] and as_root[-4:] == seen[0]
    assert "--allow-root" in as_root and "--allow-root" not in as_user
    assert f"--ServerApp.root_dir={REPO_ROOT}" in as_user
    assert lab_module.lab_command(["--allow-root"], as_root=True).count("--allow-root") == 1


def test_lab_environment_puts_the_checkout_first_once():
    base = {"JUPYTER_CONFIG_PATH": os.pathsep.join(["/elsewhere", str(lab_module.CONFIG_DIR)]),
            "PYTHONPATH": os.pathsep.join([str(REPO_ROOT / "pitrepro" / ".."), "/other"]), "HOME": "/home/x"}
    original = dict(base)
    env = lab_module.lab_environment(base)
    assert env["JUPYTER_CONFIG_PATH"].split(os.pathsep) == [str(lab_module.CONFIG_DIR), "/elsewhere"]
    assert env["PYTHONPATH"].split(os.pathsep) == [str(REPO_ROOT), "/other"]
    assert env["HOME"] == "/home/x" and base == original
    assert (lab_module.CONFIG_DIR / "labconfig" / "default_setting_overrides.json").is_file()


def _settings_package() -> dict:
    import tomllib

    return tomllib.loads((REPO_ROOT / ".jupyter" / "pyproject.toml").read_text())


def test_the_settings_package_copies_the_viewer_and_the_kernel_extension_into_the_environment():
    """``pip install ./.jupyter`` puts the two files where a plain ``jupyter lab`` of this Python reads them."""
    import jupyter_core.paths
    from jupyterlab.labapp import LabApp

    data_files = _settings_package()["tool"]["setuptools"]["data-files"]
    assert set(data_files) == {"share/jupyter/lab/settings/overrides.d", "etc/jupyter/jupyter_server_config.d"}
    sources = {target: [REPO_ROOT / ".jupyter" / name for name in names] for target, names in data_files.items()}
    assert all(path.is_file() for paths in sources.values() for path in paths)
    [viewer] = sources["share/jupyter/lab/settings/overrides.d"]
    assert json.loads(viewer.read_text())["@jupyterlab/docmanager-extension:plugin"]["defaultViewers"] == {
        "python": "Jupytext Notebook"}
    [server] = sources["etc/jupyter/jupyter_server_config.d"]
    assert json.loads(server.read_text())["ServerApp"]["jpserver_extensions"] == {"pitrepro.build.kernelspec": True}
    # the folders are this environment's: JupyterLab's application settings and Jupyter's config path
    if not os.environ.get("JUPYTERLAB_DIR"):
        assert Path(LabApp().app_settings_dir) == Path(sys.prefix) / "share" / "jupyter" / "lab" / "settings"
    assert str(Path(sys.prefix) / "etc" / "jupyter") in jupyter_core.paths.ENV_CONFIG_PATH


def test_the_kernel_extension_offers_only_the_environments_kernel(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from traitlets.config import Config

    from pitrepro.build import kernelspec

    decoy = tmp_path / "kernels" / "python3"
    decoy.mkdir(parents=True)
    (decoy / "kernel.json").write_text(json.dumps({"argv": ["/bin/false", "{connection_file}"],
                                                   "display_name": "Decoy", "language": "python"}))
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path))
    specs = kernelspec.EnvironmentKernelOnly().get_all_specs()
    assert set(specs) == {"python3"} and specs["python3"]["spec"]["display_name"] == KERNEL
    assert Path(specs["python3"]["spec"]["argv"][0]).resolve() == Path(sys.executable).resolve()
    assert kernelspec._jupyter_server_extension_points() == [{"module": "pitrepro.build.kernelspec"}]
    plain = SimpleNamespace(config=Config(), kernel_spec_manager_class=None)
    kernelspec._link_jupyter_server_extension(plain)
    assert plain.kernel_spec_manager_class is kernelspec.EnvironmentKernelOnly
    chosen = SimpleNamespace(config=Config({"ServerApp": {"kernel_spec_manager_class": "x.Y"}}),
                             kernel_spec_manager_class="x.Y")
    kernelspec._link_jupyter_server_extension(chosen)  # a manager the user configured stays
    assert chosen.kernel_spec_manager_class == "x.Y"
