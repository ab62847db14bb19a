"""Shared set-up: the repository on sys.path, and bpy with Kajiya registered."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))


@pytest.fixture(scope="session")
def bpy_kajiya():
    """bpy with the add-on registered once for the session."""
    import bpy
    import addon
    addon.register()
    yield bpy
    addon.unregister()


@pytest.fixture(scope="session")
def cornell_blend(tmp_path_factory):
    import runpy
    path = str(tmp_path_factory.mktemp("scenes") / "cornell_box.blend")
    runpy.run_path(os.path.join(ROOT, "scenes", "cornell_box.py"))["main"](["cornell_box.py", path])
    return path
