"""Shared set-up for the Blender tests: the add-on from the source tree, the fixture, a tiny test runner. A test
runs the same in a Blender binary (`blender -b --factory-startup --python-exit-code 1 -P test.py`) and under the bpy
module (`python test.py` in a venv with PyPI's bpy), as blender_tests/CMakeLists.txt registers it."""
import os
import sys
import traceback

import bpy  # first: under the bpy module, importing it is what puts addon_utils on sys.path
import addon_utils  # noqa: E402
import numpy as np
from mathutils import Matrix, Vector

SOURCE_DIR = os.environ.get("MODDM_SOURCE_DIR") or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURE = os.path.join(SOURCE_DIR, "..", "shared", "fixtures", "humanml3d", "012314_new_joint_vecs.npy")
sys.path.insert(0, os.path.join(SOURCE_DIR, "addon"))

addon_utils.enable("moddm", default_set=True)
import moddm  # noqa: E402
from moddm import compat, generation, native  # noqa: E402,F401  (re-exported to the tests)

# The add-on's preferences: keyed by its package, "moddm" here, bl_ext.<repository>.moddm when an extension.
PREFERENCES = bpy.context.preferences.addons[moddm.__name__].preferences

# A trained model: MODDM_MODEL_DIR, else the one the add-on ships with (tests that need it skip without it).
MODEL_DIR = os.environ.get("MODDM_MODEL_DIR") or generation.default_model_dir()


def have_generator():
    return hasattr(native.module(), "Generator") and os.path.isdir(MODEL_DIR)


def end_process(code):
    """Exit with `code`. bpy 4.5 as a module can hang for ever in its C++ exit handlers (the state of its
    file-closing thread is destroyed while the thread waits on it), so under the module the process ends without
    them, its output flushed; in a Blender binary sys.exit is the script's exit code."""
    if bpy.app.binary_path:
        sys.exit(code)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


# How blender_command runs a script (or, after -c, Python text) under the bpy module: as __main__, then out the
# way end_process goes, which a script of the add-on's (batch.py) does not know about.
_MODULE_RUNNER = """import os, runpy, sys, traceback
what, source = sys.argv[1:3]
sys.argv = [source] + sys.argv[3:]
try:
    if what == "-c":
        import bpy
        exec(compile(source, "<expr>", "exec"), {"__name__": "__main__"})
    else:
        runpy.run_path(source, run_name="__main__")
    code = 0
except SystemExit as stop:
    if stop.code is None or isinstance(stop.code, int):
        code = stop.code or 0
    else:
        print(stop.code, file=sys.stderr)
        code = 1
except BaseException:
    traceback.print_exc()
    code = 1
sys.stdout.flush()
sys.stderr.flush()
os._exit(code)
"""


def blender_command(*args, script=None, expr=None):
    """The command that runs `script` (or the Python `expr`) in a new headless Blender of the same release as this
    one, with `args` after `--`. Under the bpy module there is no binary (bpy.app.binary_path is empty): the same
    Python interpreter runs it then, importing bpy as the tests do."""
    if bpy.app.binary_path:
        run = ["-P", script] if script else ["--python-expr", expr]
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code", "1", *run, "--", *args]
    return [sys.executable, "-c", _MODULE_RUNNER, *(["-P", script] if script else ["-c", expr]), "--", *args]


def fixture_features():
    return np.load(FIXTURE).astype(np.float32)


def reset():
    """An empty scene (the add-on stays registered)."""
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for collection in (bpy.data.actions, bpy.data.armatures, bpy.data.meshes):
        for item in list(collection):
            collection.remove(item)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, 250


def world_heads(obj, frames):
    """(len(frames), bones, 3) world-space pose-bone heads, evaluated per frame, in obj.pose.bones order."""
    scene = bpy.context.scene
    out = []
    for frame in frames:
        scene.frame_set(int(frame))
        matrix = obj.matrix_world
        out.append([tuple(matrix @ bone.head) for bone in obj.pose.bones])
    return np.array(out)


def mixamo_rig(scale=0.01):
    """A Mixamo-named rig as FBX imports bring it (centimetres, Y-up armature under a 0.01 scale and a 90 degree
    object rotation), other proportions, an A-pose, other rolls, no toe bones, and an unmapped extra bone
    between hips and spine."""
    from moddm.armature import rest_heads
    skeleton = native.Skeleton()
    data = bpy.data.armatures.new("mixamo")
    obj = bpy.data.objects.new("mixamo", data)
    bpy.context.scene.collection.objects.link(obj)
    obj.scale = (scale, scale, scale)
    obj.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    rest = rest_heads(skeleton) * 1.15 / scale
    names = {"pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
             "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine1", "left_ankle": "LeftFoot",
             "right_ankle": "RightFoot", "spine3": "Spine2", "neck": "Neck", "left_collar": "LeftShoulder",
             "right_collar": "RightShoulder", "head": "Head", "left_shoulder": "LeftArm",
             "right_shoulder": "RightArm", "left_elbow": "LeftForeArm", "right_elbow": "RightForeArm",
             "left_wrist": "LeftHand", "right_wrist": "RightHand"}
    # A-pose: arms raised 45 degrees about the shoulders.
    for side, sign in (("left", 1), ("right", -1)):
        pivot = rest[skeleton.joint_names.index(f"{side}_shoulder")].copy()
        turn = np.array(Matrix.Rotation(sign * np.radians(-45), 3, 'Y'))
        for part in ("elbow", "wrist"):
            j = skeleton.joint_names.index(f"{side}_{part}")
            rest[j] = pivot + turn @ (rest[j] - pivot)
    rest = rest @ np.array(Matrix.Rotation(np.pi / 2, 3, 'X'))  # world (Z up) -> armature space (Y up)
    bones = {}
    for j, joint in enumerate(skeleton.joint_names):
        if joint not in names:
            continue
        bone = data.edit_bones.new("mixamorig:" + names[joint])
        bone.head = Vector(rest[j])
        child = skeleton.primary_child(j)
        tip = rest[child] if child is not None and skeleton.joint_names[child] in names else rest[j] + (0, 8, 0)
        bone.tail = Vector(tip)
        bone.roll = 0.3 * j
        bones[j] = bone
    extra = data.edit_bones.new("mixamorig:Extra")
    extra.head, extra.tail = bones[0].head, bones[0].head + Vector((0, 3, 0))
    extra.parent = bones[0]
    for j, bone in bones.items():
        p = skeleton.parents[j]
        if p >= 0:
            bone.parent = extra if p == 0 else bones[p]
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj


SKIP_EXIT_CODE = 77  # blender_tests/CMakeLists.txt gives ctest the same SKIP_RETURN_CODE


class Suite:
    def __init__(self, name):
        self.name, self.passed, self.failed, self.skipped, self.not_applicable = name, 0, 0, 0, 0

    def run(self, test):
        only = os.environ.get("MODDM_TEST_ONLY")  # comma-separated test names, to run a few while iterating
        if only and test.__name__ not in only.split(","):
            return
        reset()
        try:
            test()
        except Exception:  # a failing test is reported and counted; the rest still run
            self.failed += 1
            print(f"FAIL {test.__name__}")
            traceback.print_exc()
        else:
            self.passed += 1
            print(f"ok   {test.__name__}")

    def skip(self, test, reason):
        self.skipped += 1
        print(f"SKIP {test.__name__}: {reason}")

    def does_not_apply(self, test, reason):
        """A test of something this Blender release does not have (extensions before 4.2): said with the reason,
        and the suite still passes. A skip, by contrast, is something missing that the run should have had."""
        self.not_applicable += 1
        print(f"N/A  {test.__name__}: {reason}")

    def finish(self):
        """Exits 1 on a failure; SKIP_EXIT_CODE when a test was skipped, so that ctest reports the suite as skipped
        (and scripts/test.sh fails) rather than as passed."""
        print(f"{self.name}: {self.passed} passed, {self.failed} failed, {self.skipped} skipped"
              + (f", {self.not_applicable} not applicable to Blender {bpy.app.version_string}"
                 if self.not_applicable else ""))
        end_process(1 if self.failed else SKIP_EXIT_CODE if self.skipped else 0)
