"""JupyterLab started as a user starts it in the checkout, driven in headless Chromium.

The README's path: after ``pip install -r environment.txt`` (which installs ``./.jupyter``, the checkout's
JupyterLab settings, into the environment), a plain ``jupyter lab`` in the checkout opens ``notebooks/*.py`` as
notebooks by a double-click, offers only "Python 3 (ipykernel)", and opening, running and saving a notebook
leaves ``git status`` clean. The browser test starts exactly that: this environment's ``python -m jupyterlab``
with no option but the port, the token, ``--no-browser`` and ``--allow-root`` as root (the README's root note),
in a copy of the checkout (its working tree, committed into a fresh git repository) whose root is first on
``PYTHONPATH`` as the editable install (``-e .``) puts the user's checkout. Nothing of ``pitrepro.build.lab`` is
used: the viewer and the kernel must come from the environment. The user folders (``JUPYTER_CONFIG_DIR``,
``JUPYTER_DATA_DIR``) are empty, so nothing of the user's own settings can help, except decoy kernelspecs in
the data folder, one of them named ``python3``; pytest's variables are dropped, as a user's shell has none
(:func:`pitrepro.config.live_kernel` reads the environment of the kernel's launcher).

Every notebook is opened by a double-click in the file browser and must open as a notebook whose kernel,
"Python 3 (ipykernel)", starts. :data:`RUN_FULLY` is run cell by cell to the end (``PITREPRO_FAST=1`` in the
kernel's environment) while the others open, and must draw a plot; every notebook is then saved. After every
save ``git status`` of the copy must be clean: the committed headers are what jupytext writes from JupyterLab
(``notebooks/jupytext.toml`` leaves out the version numbers). The server is started once for the module, and
the browser waits for the page's own events (a save's response, the cells' prompts), not for fixed times.

``python -m pitrepro lab`` (the README's first way) gets its own server, for the kernel it offers. Uses the
headless Chromium of the suite (``conftest.browser``: Debian's ``chromium`` and the ``playwright`` Python package); a failure's
screenshot and the servers' logs go to ``build/test_lab/``.
"""

import contextlib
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
from helpers import CHROMIUM_ARGS, chromium_executable  # the session's Chromium is conftest's browser fixture


#: The notebook run to its end in the browser, the shortest in FAST mode that draws plots (the others are opened
#: and saved: running them all takes minutes).
RUN_FULLY = "04"
KERNEL = "Python 3 (ipykernel)"
SHOTS = REPO_ROOT / "build" / "test_lab"
#: The visible notebook in JupyterLab's main area (the hidden tabs carry lm-mod-hidden).
CURRENT = "#jp-main-dock-panel .jp-NotebookPanel:not(.lm-mod-hidden)"
#: JupyterLab's first start builds its settings and workspace in the empty user folders; the machine may be loaded.
START_TIMEOUT, UI_TIMEOUT, RUN_TIMEOUT = 120, 120_000, 600_000
#: test_site's flags with the network still off, except for the loopback address the server listens on.
LAB_CHROMIUM_ARGS = [arg + ", EXCLUDE 127.0.0.1" if arg.startswith("--host-resolver-rules=") else arg
                     for arg in CHROMIUM_ARGS]
#: True once every non-empty code cell of the visible notebook carries its execution number, or a cell failed
#: (Run All stops there), and none is waiting for the kernel.
RUN_FINISHED = """([panel, expected]) => {
  const notebook = document.querySelector(panel);
  if (!notebook) return false;
  const prompts = [...notebook.querySelectorAll('.jp-CodeCell .jp-InputPrompt')].map(p => p.textContent.trim());
  if (prompts.includes('[*]:')) return false;
  const numbered = prompts.filter(text => /^\\[\\d+\\]:$/.test(text)).length;
  const failed = [...notebook.querySelectorAll('.jp-OutputArea-output')].some(o => o.textContent.includes('Traceback'));
  return numbered >= expected || failed;
}"""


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


def _as_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


@contextlib.contextmanager
def _server(root: Path, command: list[str], env_extra: dict[str, str]):
    """``(base url, token, checkout copy)`` of a JupyterLab started by ``command`` (without its port and token
    options) in a copy of the checkout under ``root``, with empty user folders holding decoy kernelspecs."""
    checkout = _copy_checkout(root / "checkout")
    kernels = root / "user-data" / "kernels"
    for name in ("python3", "decoy"):
        (kernels / name).mkdir(parents=True)
        (kernels / name / "kernel.json").write_text(json.dumps(
            {"argv": ["/bin/false", "{connection_file}"], "display_name": f"Decoy {name}", "language": "python"}))
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JUPYTER", "PITREPRO", "JPY_", "PYTEST_"))}
    env.update(JUPYTER_CONFIG_DIR=str(root / "user-config"), JUPYTER_DATA_DIR=str(root / "user-data"),
               JUPYTER_RUNTIME_DIR=str(root / "runtime"), IPYTHONDIR=str(root / "ipython"), PITREPRO_FAST="1",
               **env_extra)
    token = "pitrepro-test"
    log = open(root / "lab.log", "w")
    server = subprocess.Popen([*command, "--no-browser", f"--port={_free_port()}", f"--IdentityProvider.token={token}"],
                              cwd=checkout, env=env, stdout=log, stderr=subprocess.STDOUT)
    # the server writes its address here once it listens (on the next port if another process took this one)
    info = root / "runtime" / f"jpserver-{server.pid}.json"
    try:
        deadline = time.monotonic() + START_TIMEOUT
        while True:
            assert server.poll() is None, f"JupyterLab exited:\n{(root / 'lab.log').read_text()[-3000:]}"
            try:
                base = f"http://127.0.0.1:{json.loads(info.read_text())['port']}"
                _get(f"{base}/api/status?token={token}")
                break
            except (OSError, ValueError, KeyError):  # not written yet, half written, or not answering yet
                assert time.monotonic() < deadline, f"JupyterLab did not start in {START_TIMEOUT} s"
                time.sleep(0.2)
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
        shutil.copy(root / "lab.log", SHOTS / f"{root.name}.log")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """``(base url, token, checkout copy)`` of a running ``python -m pitrepro lab``."""
    with _server(tmp_path_factory.mktemp("pitrepro_lab", numbered=False),
                 [sys.executable, "-m", "pitrepro", "lab"], {}) as server:
        yield server


@pytest.fixture(scope="module")
def jupyter_lab(tmp_path_factory):
    """``(base url, token, checkout copy)`` of a plain ``jupyter lab`` (``python -m jupyterlab``) started in the
    copy, ``--allow-root`` as root; the copy's root first on ``PYTHONPATH`` stands for the editable install."""
    root = tmp_path_factory.mktemp("jupyter_lab", numbered=False)
    path = [str(root / "checkout"), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    command = [sys.executable, "-m", "jupyterlab", *(["--allow-root"] if _as_root() else [])]
    with _server(root, command, {"PYTHONPATH": os.pathsep.join(path)}) as server:
        yield server


@pytest.mark.slow  # a JupyterLab server
@pytest.mark.xdist_group("browser")  # the plain server is the browser test's
@pytest.mark.parametrize("server", ["lab", "jupyter_lab"])
def test_only_the_environments_kernel_is_offered(server, request):
    base, token, _ = request.getfixturevalue(server)
    specs = _get(f"{base}/api/kernelspecs?token={token}")["kernelspecs"]
    assert set(specs) == {"python3"}
    spec = specs["python3"]["spec"]
    assert spec["display_name"] == KERNEL
    assert Path(spec["argv"][0]).resolve() == Path(sys.executable).resolve()


def _code_cells(source: Path) -> int:
    import jupytext

    return sum(1 for cell in jupytext.read(source).cells if cell.cell_type == "code" and cell.source.strip())


def _open_by_double_click(page, name: str) -> None:
    """Double-click ``name`` in the file browser: it must open as a notebook of :data:`KERNEL` (its kernel then
    starts on its own)."""
    page.locator(".jp-DirListing-item", has_text=name).first.dblclick()
    page.locator("#jp-main-dock-panel .lm-TabBar-tab.lm-mod-current", has_text=name).wait_for()
    opened = page.locator("#jp-main-dock-panel .jp-MainAreaWidget:not(.lm-mod-hidden)").first
    classes = opened.get_attribute("class").split()
    assert "jp-NotebookPanel" in classes, (
        f"a double-click opened {name} as {classes}, not as a notebook (is ./.jupyter installed here?)")
    page.locator(CURRENT + " .jp-Toolbar-kernelName", has_text=KERNEL).wait_for()


def _show(page, name: str) -> None:
    """Bring the tab of ``name`` to the front once its kernel has started (a decoy's would not)."""
    page.locator("#jp-main-dock-panel .lm-TabBar-tab", has_text=name).first.click()
    page.locator("#jp-main-dock-panel .lm-TabBar-tab.lm-mod-current", has_text=name).wait_for()
    page.locator(CURRENT + ' .jp-Notebook-ExecutionIndicator[data-status="idle"]').wait_for()


def _run_all(page) -> None:
    """Run > Run All Cells in the visible notebook (returns at once; the kernel runs the cells)."""
    page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
    page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()


def _check_run(page, name: str, expected: int) -> None:
    """Wait for the visible notebook's run to end: no cell may fail, all ``expected`` non-empty code cells must
    have run (Run All stops at the first error) and a plot must be drawn."""
    page.wait_for_function(RUN_FINISHED, arg=[CURRENT, expected], polling=250, timeout=RUN_TIMEOUT)
    errors = page.locator(CURRENT + " .jp-OutputArea-output", has_text="Traceback").all_text_contents()
    assert not errors, f"{name} raised: {errors[0][:2000]}"
    texts = [t.strip() for t in page.locator(CURRENT + " .jp-CodeCell .jp-InputPrompt").all_text_contents()]
    numbered = [t for t in texts if t.startswith("[") and t[1:-2].isdigit()]
    assert len(numbered) == expected, f"{name}: {len(numbered)} of {expected} code cells ran ({texts})"
    assert page.locator(CURRENT + " .jp-OutputArea-output img").count() >= 1, f"{name} drew no plot"


def _save(page, name: str) -> None:
    """Ctrl+S in the visible notebook; returns once the server has written the file."""
    page.locator(CURRENT + " .jp-Notebook").click(position={"x": 5, "y": 5})
    with page.expect_response(lambda r: r.request.method == "PUT"
                              and r.url.split("?")[0].endswith(f"/api/contents/notebooks/{name}")) as saved:
        page.keyboard.press("Control+s")
    assert saved.value.ok, f"saving {name}: HTTP {saved.value.status}"


@pytest.fixture(scope="module")
def lab_browser(browser):
    """A second Chromium of the session's playwright, with :data:`LAB_CHROMIUM_ARGS`."""
    lab_browser = browser.browser_type.launch(executable_path=chromium_executable(), headless=True, args=LAB_CHROMIUM_ARGS)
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
def test_notebooks_open_with_a_double_click_run_and_save_clean(jupyter_lab, lab_browser):
    base, token, checkout = jupyter_lab
    notebooks = sorted((checkout / "notebooks").glob("[0-9][0-9]_*.py"))
    assert any(path.name.startswith(RUN_FULLY + "_") for path in notebooks)
    context = lab_browser.new_context(viewport={"width": 1400, "height": 1000})
    context.set_default_timeout(UI_TIMEOUT)
    page = context.new_page()
    try:
        page.goto(f"{base}/lab?token={token}")
        page.locator(".jp-DirListing-item", has_text="notebooks").first.dblclick()
        page.locator(".jp-DirListing-item", has_text=notebooks[0].name).first.wait_for()
        # the notebook to run first, so that its kernel computes while the browser opens the others
        ran, *others = sorted(notebooks, key=lambda path: not path.name.startswith(RUN_FULLY + "_"))
        _open_by_double_click(page, ran.name)
        _show(page, ran.name)
        _run_all(page)
        for path in others:  # their kernels start side by side
            _open_by_double_click(page, path.name)
        for path in [*others, ran]:
            _show(page, path.name)
            if path == ran:
                _check_run(page, path.name, _code_cells(path))
            _save(page, path.name)
            status = _git(checkout, "status", "--porcelain", "--untracked-files=all")
            assert status == "", f"after saving {path.name}:\n{status}{_git(checkout, 'diff')[:3000]}"
    except Exception:
        SHOTS.mkdir(parents=True, exist_ok=True)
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
