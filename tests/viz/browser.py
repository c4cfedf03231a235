"""Headless Chromium for the results page's tests: the page's DOM after its scripts ran, and a
screenshot. Tests that need it are skipped where chromium is not installed (.ci/run installs
Debian's chromium)."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")

# No network, no GPU: WebGL runs on SwiftShader; the flags keep Chromium from calling out.
_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
          "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
          "--virtual-time-budget=15000", "--window-size=1280,800"]


def _chromium(url: str, profile: Path, *extra: str) -> str:
    result = subprocess.run([CHROMIUM, *_FLAGS, f"--user-data-dir={profile}", *extra, url],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def body_attributes(page: Path, fragment: str, profile: Path) -> dict:
    """The ``<body>`` element's data- attributes after the page's scripts ran."""
    dom = _chromium(page.resolve().as_uri() + fragment, profile, "--dump-dom")
    body = re.search(r"<body([^>]*)>", dom)
    assert body, dom[:500]
    return dict(re.findall(r'data-([\w-]+)="([^"]*)"', body.group(1)))


def screenshot(page: Path, fragment: str, png: Path, profile: Path) -> Path:
    _chromium(page.resolve().as_uri() + fragment, profile, f"--screenshot={png}")
    assert png.is_file()
    return png
