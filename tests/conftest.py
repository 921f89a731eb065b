import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from helpers import CHROMIUM_ARGS, chromium_executable  # noqa: E402


@pytest.fixture(scope="session")
def browser():
    """The session's one headless Chromium (playwright's sync API allows one playwright per thread): the site's
    tests and the JupyterLab test share it."""
    executable = chromium_executable()
    if executable is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install -y chromium chromium-driver)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright Python package is not installed")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=executable, headless=True, args=CHROMIUM_ARGS)
        yield browser
        browser.close()
