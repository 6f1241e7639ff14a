"""A suite that skipped a test must not pass as a suite that ran everything: pytest (through tests/conftest.py)
and the Blender harness (blender_tests/harness.py) exit 77, which ctest's SKIP_RETURN_CODE lists under "did not
run" and scripts/test.sh then fails on."""
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SKIPPED = 77


def _pytest_exit(tmp_path, body):
    shutil.copy(os.path.join(ROOT, "tests", "conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_case.py").write_text(textwrap.dedent(body))
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
                          capture_output=True, text=True, cwd=tmp_path).returncode


def test_pytest_run_with_a_skip_exits_77(tmp_path):
    assert _pytest_exit(tmp_path, """
        import pytest
        def test_runs():
            pass
        def test_skips():
            pytest.skip("no fixture")
        """) == SKIPPED


def test_pytest_run_without_skips_passes_and_a_failure_still_fails(tmp_path):
    assert _pytest_exit(tmp_path, "def test_runs():\n    pass\n") == 0
    assert _pytest_exit(tmp_path, """
        import pytest
        def test_fails():
            assert False
        def test_skips():
            pytest.skip("no fixture")
        """) == 1


def _harness_run(tmp_path, calls):
    """A Blender harness suite with one passing test and `calls` on a second one, run in Blender."""
    blender = shutil.which("blender")
    if not blender:
        pytest.skip("no blender on PATH")
    script = tmp_path / "suite.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {os.path.join(ROOT, 'blender_tests')!r})
        import harness
        def test_runs():
            pass
        def test_other():
            pass
        suite = harness.Suite("suite")
        suite.run(test_runs)
        {calls}
        suite.finish()
        """))
    return subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script)],
                          capture_output=True, text=True, timeout=300)


def test_blender_harness_with_a_skip_exits_77(tmp_path):
    result = _harness_run(tmp_path, 'suite.skip(test_other, "no trained model")')
    assert result.returncode == SKIPPED, result.stdout[-2000:] + result.stderr[-2000:]
    assert "suite: 1 passed, 0 failed, 1 skipped" in result.stdout


def test_blender_harness_test_that_does_not_apply_passes_and_says_why(tmp_path):
    result = _harness_run(tmp_path, 'suite.does_not_apply(test_other, "not in this release")')
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "N/A  test_other: not in this release" in result.stdout
    assert "suite: 1 passed, 0 failed, 0 skipped, 1 not applicable to Blender " in result.stdout
