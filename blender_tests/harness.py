"""Shared set-up for the Blender tests: the add-on from the source tree, the fixture, a tiny test runner."""
import os
import sys
import traceback

import addon_utils
import bpy
import numpy as np

SOURCE_DIR = os.environ.get("MODDM_SOURCE_DIR") or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURE = os.path.join(SOURCE_DIR, "..", "shared", "fixtures", "humanml3d", "012314_new_joint_vecs.npy")
sys.path.insert(0, os.path.join(SOURCE_DIR, "addon"))

addon_utils.enable("moddm", default_set=True)
from moddm import generation, native  # noqa: E402,F401  (re-exported to the tests)

# A trained model: MODDM_MODEL_DIR, else the one the add-on ships with (tests that need it skip without it).
MODEL_DIR = os.environ.get("MODDM_MODEL_DIR") or generation.default_model_dir()


def have_generator():
    return hasattr(native.module(), "Generator") and os.path.isdir(MODEL_DIR)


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


class Suite:
    def __init__(self, name):
        self.name, self.passed, self.failed, self.skipped = name, 0, 0, 0

    def run(self, test):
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

    def finish(self):
        print(f"{self.name}: {self.passed} passed, {self.failed} failed, {self.skipped} skipped")
        sys.exit(1 if self.failed else 0)
