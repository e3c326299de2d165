"""Shared test set-up: headless MuJoCo rendering, and Debian's Chromium for the browser tests."""

from __future__ import annotations

import os

# Before any test module imports mujoco: render through EGL (Mesa on the CPU), never GLFW.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from bench.browser_tabs import CHROMIUM, CHROMIUM_ARGS  # noqa: E402


@pytest.fixture(scope="session")
def browser_type_launch_args(pytestconfig):
    """pytest-playwright's launch arguments: the system Chromium (never `playwright install`)."""
    return {"executable_path": CHROMIUM, "headless": True, "args": CHROMIUM_ARGS}
