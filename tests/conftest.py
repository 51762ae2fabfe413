"""Shared fixtures and the test tiers. Browser fixtures: a real headless Chromium (Debian's /usr/bin/chromium) driven by
Playwright. A missing browser FAILS the browser tests with a clear message (CI installs it);
`playwright install` is never run."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
TIERS = ("unit", "integration", "results")  # tests/<tier>/: a marker of that name on every test in it


def pytest_collection_modifyitems(config, items):
    """Mark each test with its folder's tier, so `-m unit` (the fast part) or `-m "not results"` selects."""
    for item in items:
        rel = Path(item.path).resolve().relative_to(TESTS).parts
        if rel and rel[0] in TIERS:
            item.add_marker(getattr(pytest.mark, rel[0]))


@pytest.fixture(scope="session")
def speeding_walker():
    """tests/data/walk_speeding_paper.toml: a walker on the paper's physics that speeds up from 1.0 to
    1.7 m/s and falls at 6.28 s (walk_fwd_paper before the steady-speed search)."""
    from reflexcore.preset import load_preset
    return load_preset(TESTS / "data" / "walk_speeding_paper.toml")


CHROMIUM = os.environ.get("REFLEXGAIT_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
SCREENSHOTS = Path(__file__).resolve().parent.parent / "artifacts" / "screenshots"


@pytest.fixture(scope="session")
def chromium_path() -> str:
    """Path of the Chromium executable; fails (does not skip) when it is missing."""
    path = CHROMIUM if os.path.isabs(CHROMIUM) else (shutil.which(CHROMIUM) or CHROMIUM)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        pytest.fail(f"browser tests need Chromium at {path} (apt-get install chromium, or set "
                    f"REFLEXGAIT_CHROMIUM); it is missing", pytrace=False)
    return path


@pytest.fixture(scope="session")
def browser(chromium_path):
    """One headless Chromium for the session."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("browser tests need the playwright Python package (pip install playwright)", pytrace=False)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium_path, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="session")
def screenshots_dir() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS
