"""scripts/install_addon.sh links the add-on into a scripts folder, from which Blender enables it; without LibTorch,
enabling it says what to install."""
import importlib.machinery
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from harness import SOURCE_DIR, Suite, blender_command  # noqa: E402


def test_install_and_enable():
    scripts = tempfile.mkdtemp(prefix="moddm_scripts_")
    install = subprocess.run(["bash", os.path.join(SOURCE_DIR, "scripts", "install_addon.sh"), scripts, "--no-enable"],
                             capture_output=True, text=True)
    assert install.returncode == 0, install.stderr
    link = os.path.join(scripts, "addons", "moddm")
    assert os.path.realpath(link) == os.path.realpath(os.path.join(SOURCE_DIR, "addon", "moddm"))
    check = ("import addon_utils, bpy; addon_utils.enable('moddm', default_set=True, handle_error=None); "
             "import moddm, os; assert os.path.realpath(moddm.__file__).startswith(os.path.realpath(%r)); "
             "bpy.ops.moddm.create_reference_armature(); "
             "assert len(bpy.context.scene.moddm.target.data.bones) == 22; print('ENABLED', moddm.bl_info['version'])"
             % link)
    result = subprocess.run(blender_command(expr=check), capture_output=True, text=True,
                            env=dict(os.environ, BLENDER_USER_SCRIPTS=scripts), timeout=120)
    assert result.returncode == 0 and "ENABLED (0, 1, 0)" in result.stdout, result.stdout[-2000:] + result.stderr[-2000:]


def test_enable_without_libtorch():
    """On a machine without LibTorch the add-on enables, names the package to install (no traceback), and the
    operators report the same."""
    folder = tempfile.mkdtemp(prefix="moddm_no_libtorch_")
    addon = os.path.join(folder, "scripts", "addons", "moddm")
    shutil.copytree(os.path.join(SOURCE_DIR, "addon", "moddm"), addon,
                    ignore=shutil.ignore_patterns("_moddm*", "__pycache__"))
    # A stand-in _moddm for this Python that needs a LibTorch library, as the real one does, that no machine has
    # (this one may well have Debian's libtorch_cpu.so.1.13).
    library = os.path.join(folder, "libtorch_cpu.so.999")
    empty_library = ["cc", "-shared", "-Wl,--no-as-needed", "-x", "c", "/dev/null", "-x", "none", "-o"]
    subprocess.run(empty_library + [library, "-Wl,-soname,libtorch_cpu.so.999"], check=True)
    subprocess.run(empty_library + [os.path.join(addon, "_moddm" + importlib.machinery.EXTENSION_SUFFIXES[0]),
                                    library], check=True)
    os.remove(library)
    check = ("import addon_utils, bpy\n"
             "addon_utils.enable('moddm', default_set=True, handle_error=None)\n"
             "print('ENABLED', 'moddm' in bpy.context.preferences.addons)\n"
             "try:\n"
             "    bpy.ops.moddm.create_reference_armature()\n"
             "except RuntimeError as error:\n"
             "    print('REPORTED', error)\n")
    result = subprocess.run(blender_command(expr=check), capture_output=True, text=True, timeout=120,
                            env=dict(os.environ, BLENDER_USER_SCRIPTS=os.path.join(folder, "scripts")))
    output = result.stdout + result.stderr
    assert result.returncode == 0 and "ENABLED True" in output, output[-3000:]
    assert "Traceback" not in output, output[-3000:]
    advice = "moddm needs LibTorch, which is not installed (libtorch_cpu.so.999: cannot open shared object file"
    assert f"moddm: {advice}" in output and "sudo apt-get install libtorch1.13" in output, output[-3000:]
    assert "REPORTED" in output and advice in output.split("REPORTED")[1], output[-3000:]


def test_manifest():
    import tomllib
    with open(os.path.join(SOURCE_DIR, "addon", "moddm", "blender_manifest.toml"), "rb") as f:
        manifest = tomllib.load(f)
    import moddm
    assert manifest["id"] == "moddm" and manifest["type"] == "add-on"
    assert tuple(int(v) for v in manifest["version"].split(".")) == moddm.bl_info["version"]
    assert manifest["blender_version_min"] >= "4.2.0" and moddm.bl_info["blender"] == (3, 4, 0)


suite = Suite("test_install")
suite.run(test_install_and_enable)
suite.run(test_enable_without_libtorch)
suite.run(test_manifest)
suite.finish()
