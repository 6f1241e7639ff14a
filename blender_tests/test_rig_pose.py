"""One rig-pose stage for the command line and Blender: `moddm generate --out x.bvh` and the add-on's action on the
reference armature, for the same prompt and seed, put every joint at the same place and turn every bone alike."""
import builtins
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from harness import MODEL_DIR, SOURCE_DIR, Suite, have_generator, native, world_heads  # noqa: E402

from moddm import generation  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

skeleton = native.Skeleton()
PROMPT = "a person walks forward and waves the right hand"
CLI = os.path.join(os.environ.get("MODDM_BUILD_DIR") or os.path.join(SOURCE_DIR, "build"), "native", "cli", "moddm")


def import_bvh(path):
    """Blender's own BVH importer; Debian's 3.4 opens files with mode 'rU', which Python 3.11 refuses."""
    real_open = builtins.open

    def open_without_u(file, mode="r", *args, **kwargs):
        return real_open(file, mode.replace("U", ""), *args, **kwargs)
    builtins.open = open_without_u
    try:
        assert bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=False, update_scene_duration=False) == {'FINISHED'}
    finally:
        builtins.open = real_open
    return bpy.context.view_layer.objects.active


def turns(obj, names, frame):
    """World rotation of each named pose bone from its rest, at `frame`."""
    bpy.context.scene.frame_set(frame)
    world = np.array(obj.matrix_world.to_3x3().normalized())
    out = []
    for name in names:
        bone = obj.pose.bones[name]
        posed = world @ np.array(bone.matrix.to_3x3().normalized())
        rest = world @ np.array(bone.bone.matrix_local.to_3x3().normalized())
        out.append(posed @ rest.T)
    return np.array(out)


def compare(foot_contacts):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "walk.bvh")
        command = [CLI, "generate", PROMPT, "--seconds", "6", "--seed", "1", "--steps", "10", "--model", MODEL_DIR,
                   "--out", path, "--foot-cleanup", "on" if foot_contacts else "off"]
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        features = generation.generate(generation.Request(PROMPT, seconds=6.0, steps=10, seed=1), MODEL_DIR)[0]
        reference = create_reference_armature(bpy.context, mannequin=False)
        generation.apply_features(bpy.context.scene, RigBinding(reference), features, PROMPT, foot_contacts)
        frames = len(features)
        imported = import_bvh(path)
    names = skeleton.joint_names
    keyed = world_heads(reference, range(1, frames + 1))[:, [reference.pose.bones.find(n) for n in names]]
    read = world_heads(imported, range(1, frames + 1))[:, [imported.pose.bones.find(n) for n in names]]
    distance = np.linalg.norm(keyed - read, axis=-1)
    angles = []
    for frame in range(1, frames + 1, 7):
        a, b = turns(reference, names, frame), turns(imported, names, frame)
        cos = (np.trace(np.einsum("jab,jcb->jac", a, b), axis1=1, axis2=2) - 1.0) / 2.0
        angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    angles = np.array(angles)
    moved = np.linalg.norm(np.ptp(keyed[:, 0], axis=0))
    print(f"  cleanup {'on' if foot_contacts else 'off'}: {frames} frames, CLI BVH vs Blender action: joints max "
          f"{distance.max() * 1000:.4f} mm, mean {distance.mean() * 1000:.4f} mm; bone turns max {angles.max():.4f} deg "
          f"(chest {angles[:, names.index('spine3')].max():.4f}); pelvis travels {moved:.2f} m")
    assert moved > 0.2, "the motion moves"
    assert distance.max() < 1e-3, distance.max()
    assert angles.max() < 0.1, angles.max()


def test_cli_bvh_matches_blender_action():
    compare(True)


def test_cli_bvh_matches_without_cleanup():
    compare(False)


suite = Suite("test_rig_pose")
for test in (test_cli_bvh_matches_blender_action, test_cli_bvh_matches_without_cleanup):
    if have_generator() and os.path.isfile(CLI):
        suite.run(test)
    else:
        suite.skip(test, f"needs _moddm.Generator, a trained model in {MODEL_DIR} and the CLI at {CLI}")
suite.finish()
