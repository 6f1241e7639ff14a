"""pytest setup: import the compiled core `_moddm` directly, since the add-on package imports bpy."""
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "addon", "moddm"))

FIXTURES = os.path.join(ROOT, "..", "shared", "fixtures", "humanml3d")
SKIP_EXIT_CODE = 77  # tests/CMakeLists.txt gives ctest the same SKIP_RETURN_CODE


def pytest_sessionfinish(session, exitstatus):
    """A run that passed but skipped tests exits SKIP_EXIT_CODE, so that ctest shows it as skipped, not passed."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if exitstatus == 0 and reporter is not None and reporter.stats.get("skipped"):
        session.exitstatus = SKIP_EXIT_CODE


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
