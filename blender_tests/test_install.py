"""scripts/install_addon.sh links the add-on into a scripts folder, from which Blender enables it."""
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
from harness import SOURCE_DIR, Suite  # noqa: E402


def test_install_and_enable():
    scripts = tempfile.mkdtemp(prefix="moddm_scripts_")
    install = subprocess.run(["bash", os.path.join(SOURCE_DIR, "scripts", "install_addon.sh"), scripts, "--no-enable"],
                             capture_output=True, text=True, env=dict(os.environ, BLENDER=bpy.app.binary_path))
    assert install.returncode == 0, install.stderr
    link = os.path.join(scripts, "addons", "moddm")
    assert os.path.realpath(link) == os.path.realpath(os.path.join(SOURCE_DIR, "addon", "moddm"))
    check = ("import addon_utils, bpy; addon_utils.enable('moddm', default_set=True, handle_error=None); "
             "import moddm, os; assert os.path.realpath(moddm.__file__).startswith(os.path.realpath(%r)); "
             "bpy.ops.moddm.create_reference_armature(); "
             "assert len(bpy.context.scene.moddm.target.data.bones) == 22; print('ENABLED', moddm.bl_info['version'])"
             % link)
    result = subprocess.run([bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1",
                             "--python-expr", check], capture_output=True, text=True,
                            env=dict(os.environ, BLENDER_USER_SCRIPTS=scripts), timeout=120)
    assert result.returncode == 0 and "ENABLED (0, 1, 0)" in result.stdout, result.stdout[-2000:] + result.stderr[-2000:]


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
suite.run(test_manifest)
suite.finish()
