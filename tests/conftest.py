"""Shared fixtures: a factory-fresh Blender file per test, and small exact-render scenes."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture
def fresh():
    """An empty scene; every test starts from factory settings so no state leaks between tests."""
    from parallax_addon import scenes

    return scenes.reset()
