"""Exports of a keyed motion: BVH (re-imported: joint positions), FBX (re-imported: positions and timing),
glTF binary (timing), .blend."""
import builtins
import json
import os
import struct
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from harness import Suite, compat, fixture_features, native, reset, world_heads  # noqa: E402

from moddm import generation  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402
from moddm.export import export  # noqa: E402
from moddm.native import ModdmError  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

TOLERANCE = 0.01
skeleton = native.Skeleton()
folder = tempfile.mkdtemp(prefix="moddm_export_")
PROMPT = "a person walks forward"  # the action's name, as a generation names it


def keyed_fixture(mannequin=True):
    obj = create_reference_armature(bpy.context, mannequin=mannequin)
    features = fixture_features()
    generation.apply_features(bpy.context.scene, RigBinding(obj), features, PROMPT, foot_contacts=False)
    return obj, generation.decode(features, skeleton, False)


def imported_heads(obj, frames):
    order = [obj.pose.bones.find(name) for name in skeleton.joint_names]
    assert min(order) >= 0, "every joint comes back as a bone"
    return world_heads(obj, frames)[:, order]


def _import_bvh(path):
    # Blender 3.4's importer opens files with mode 'rU', which Python 3.11 removed (ENVIRONMENT.md).
    from io_anim_bvh import import_bvh
    import_bvh.open = lambda file, mode="r", *args, **kwargs: builtins.open(file, mode.replace("U", ""), *args, **kwargs)
    bpy.ops.import_anim.bvh(filepath=path, axis_forward='Y', axis_up='Z', update_scene_fps=True,
                            update_scene_duration=True)
    return bpy.context.active_object


def test_bvh_round_trip():
    obj, joints = keyed_fixture(mannequin=False)
    path = export(bpy.context, obj, os.path.join(folder, "walk.bvh"), "bvh", skeleton.fps)
    text = open(path).read()
    assert f"Frames: {len(joints)}" in text and "Frame Time: 0.050000" in text
    reset()
    imported = _import_bvh(path)
    assert imported.type == 'ARMATURE' and bpy.context.scene.render.fps == 20
    heads = imported_heads(imported, range(1, len(joints) + 1))
    error = np.linalg.norm(heads - native.to_blender(joints), axis=-1)
    print(f"  bvh: {len(joints)} frames, max joint error {error.max() * 1000:.3f} mm")
    assert error.max() < TOLERANCE


def test_fbx_round_trip():
    obj, joints = keyed_fixture()
    path = export(bpy.context, obj, os.path.join(folder, "walk.fbx"), "fbx", skeleton.fps)
    reset()
    bpy.context.scene.render.fps = 20
    bpy.ops.import_scene.fbx(filepath=path)  # the importer's defaults: the take's time 0 lands on frame 1
    imported = [o for o in bpy.context.scene.objects if o.type == 'ARMATURE'][0]
    assert any(o.type == 'MESH' for o in bpy.context.scene.objects), "the mannequin is exported too"
    # One take, named after the prompt (Blender prefixes the object), from the scene's start frame.
    takes = [a.name for a in bpy.data.actions]
    assert takes == [f"{imported.name}|{PROMPT}"], takes
    start, end = imported.animation_data.action.frame_range
    first = bpy.context.scene.frame_start
    assert (start, end) == (first, first + len(joints) - 1.0), (start, end)
    heads = imported_heads(imported, range(1, len(joints) + 1))
    error = np.linalg.norm(heads - native.to_blender(joints), axis=-1)
    print(f"  fbx: max joint error {error.max() * 1000:.3f} mm")
    assert error.max() < TOLERANCE


def _glb_json(path):
    with open(path, "rb") as f:
        magic, _, _ = struct.unpack("<4sII", f.read(12))
        assert magic == b"glTF"
        length, kind = struct.unpack("<I4s", f.read(8))
        assert kind == b"JSON"
        return json.loads(f.read(length))


def test_glb_timing_and_round_trip():
    obj, joints = keyed_fixture()
    path = export(bpy.context, obj, os.path.join(folder, "walk.glb"), "glb", skeleton.fps)
    gltf = _glb_json(path)
    assert len(gltf["animations"]) == 1, [a["name"] for a in gltf["animations"]]
    inputs = {s["input"] for s in gltf["animations"][0]["samplers"]}
    # Keys one motion frame (1/20 s) apart; Blender's frame 1 is exported at 1/fps.
    times = {(round(gltf["accessors"][i]["min"][0], 4), round(gltf["accessors"][i]["max"][0], 4)) for i in inputs}
    counts = {gltf["accessors"][i]["count"] for i in inputs}
    assert times == {(round(1 / skeleton.fps, 4), round(len(joints) / skeleton.fps, 4))}, times
    assert counts == {len(joints)}, counts
    assert {n["name"] for n in gltf["nodes"]} >= set(skeleton.joint_names)
    reset()
    bpy.context.scene.render.fps = 20
    assert compat.import_gltf(path) == {'FINISHED'}
    imported = [o for o in bpy.context.scene.objects if o.type == 'ARMATURE'][0]
    heads = imported_heads(imported, range(1, len(joints) + 1))
    error = np.linalg.norm(heads - native.to_blender(joints), axis=-1)
    print(f"  glb: max joint error {error.max() * 1000:.3f} mm")
    assert error.max() < TOLERANCE


def test_blend_and_bad_export():
    obj, _ = keyed_fixture()
    path = export(bpy.context, obj, os.path.join(folder, "walk.blend"), "blend", skeleton.fps)
    with bpy.data.libraries.load(path) as (data_from, _):
        assert PROMPT in data_from.actions
    for bad in (lambda: export(bpy.context, obj, os.path.join(folder, "x.obj"), "obj", 20),
                lambda: export(bpy.context, obj.children[0], os.path.join(folder, "x.bvh"), "bvh", 20)):
        try:
            bad()
        except ModdmError:
            continue
        raise AssertionError("a bad export request must raise ModdmError")


suite = Suite("test_export")
for test in (test_bvh_round_trip, test_fbx_round_trip, test_glb_timing_and_round_trip, test_blend_and_bad_export):
    suite.run(test)
suite.finish()
