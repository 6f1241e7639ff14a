"""The extension package: scripts/build_extension.sh builds it with Blender's own tool and validates it; this
Blender's own validator passes it, and its own installer puts it into a clean user directory, enables it as
bl_ext.user_default.moddm, and the installed add-on generates onto the reference armature with the model it
carries."""
import os
import subprocess
import sys
import tempfile
import tomllib
import zipfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
from harness import SOURCE_DIR, Suite, blender_command  # noqa: E402

EXTENSIONS = bpy.app.version >= (4, 2, 0)
# The zip (25 MB) and the user directories it is installed into, removed before the suite ends.
WORK = tempfile.TemporaryDirectory(prefix="moddm_extension_test_")
_built = []


def package():
    """The zip scripts/build_extension.sh writes, built once per run into a folder of this test's own."""
    if not _built:
        out = os.path.join(WORK.name, "dist")
        result = subprocess.run(["bash", os.path.join(SOURCE_DIR, "scripts", "build_extension.sh"), "--out", out],
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
        [name] = os.listdir(out)
        _built.append(os.path.join(out, name))
    return _built[0]


def version(text):
    return tuple(int(part) for part in text.split("."))


def test_package():
    path = package()
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
        manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
    assert os.path.basename(path) == f"moddm-{manifest['version']}-linux-x64.zip", path
    assert manifest["platforms"] == ["linux-x64"], manifest
    modules = {"_moddm.cpython-311-x86_64-linux-gnu.so", "_moddm.cpython-313-x86_64-linux-gnu.so"}
    carried = {"__init__.py", "data/presets/mixamo.json", "data/phrases", "models/default/diffusion.pt",
               "models/default/vqvae.pt", "models/default/README.md"}
    assert modules <= names, sorted(names)
    assert all(name in names or any(n.startswith(name + "/") for n in names) for name in carried), sorted(names)
    assert not any("__pycache__" in name for name in names)
    print(f"  {os.path.basename(path)}: {len(names)} files, {os.path.getsize(path) / 1e6:.1f} MB")


def test_validator():
    """This Blender's own validator: bl_pkg's blender_ext.py, what `blender --command extension validate` runs."""
    import bl_pkg
    command = [sys.executable, os.path.join(os.path.dirname(bl_pkg.__file__), "cli", "blender_ext.py"),
               "validate", package()]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "Success" in result.stdout, result.stdout[-2000:] + result.stderr[-2000:]


def test_install_enable_generate():
    """A new Blender with an empty user directory (BLENDER_USER_RESOURCES) installs the zip with its own
    installer, enables it, and generates."""
    with zipfile.ZipFile(package()) as archive:
        manifest = tomllib.loads(archive.read("blender_manifest.toml").decode())
    assert version(manifest["blender_version_min"]) <= bpy.app.version < version(manifest["blender_version_max"]), (
        f"Blender {bpy.app.version_string} is outside the manifest's range")
    user = tempfile.mkdtemp(prefix="user_", dir=WORK.name)
    script = os.path.join(user, "install.py")
    with open(script, "w") as f:
        f.write(f"""import bpy
assert bpy.utils.user_resource('EXTENSIONS').startswith({user!r}), bpy.utils.user_resource('EXTENSIONS')
assert not any('moddm' in key for key in bpy.context.preferences.addons.keys())
result = bpy.ops.extensions.package_install_files(filepath={package()!r}, repo='user_default', enable_on_install=True)
assert result == {{'FINISHED'}}, result
assert 'bl_ext.user_default.moddm' in bpy.context.preferences.addons, list(bpy.context.preferences.addons.keys())
import bl_ext.user_default.moddm as moddm
assert moddm.__file__.startswith({user!r}), moddm.__file__
assert bpy.ops.moddm.create_reference_armature() == {{'FINISHED'}}
settings = bpy.context.scene.moddm
settings.prompt, settings.seconds, settings.steps, settings.seed = "a person walks forward", 2.4, 10, 1
assert bpy.ops.moddm.generate() == {{'FINISHED'}}
action = settings.target.animation_data.action
print("GENERATED", action.name, tuple(action.frame_range))
""")
    result = subprocess.run(blender_command(script=script), capture_output=True, text=True, timeout=600,
                            env=dict(os.environ, BLENDER_USER_RESOURCES=user))
    output = result.stdout + result.stderr
    assert result.returncode == 0 and "GENERATED" in result.stdout, output[-3000:]
    print("  " + [line for line in result.stdout.splitlines() if line.startswith("GENERATED")][0])


suite = Suite("test_extension")
suite.run(test_package)
for test in (test_validator, test_install_enable_generate):
    if EXTENSIONS:
        suite.run(test)
    else:
        suite.does_not_apply(test, "extensions came with Blender 4.2; this release installs the add-on through its "
                                   "bl_info (test_install)")
WORK.cleanup()
suite.finish()
