"""pytest setup: import the compiled core `_moddm` directly, since the add-on package imports bpy."""
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "addon", "moddm"))

FIXTURES = os.path.join(ROOT, "..", "shared", "fixtures", "humanml3d")


@pytest.fixture(scope="session")
def moddm_native():
    """The compiled module; build it with `cmake --build <build dir> --target _moddm`."""
    import _moddm
    return _moddm


@pytest.fixture(scope="session")
def fixture_path():
    if not os.path.isdir(FIXTURES):
        pytest.skip(f"HumanML3D fixture not found at {FIXTURES}")
    return lambda name: os.path.join(FIXTURES, name)
