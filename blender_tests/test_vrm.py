"""VRM avatars mapped from their humanoid bone table: a rig with Japanese bone names no preset knows (and coat
tails that the shape mapping takes for legs) is exported by Blender's glTF exporter, a VRM 0.x or 1.0 humanoid
extension is written into the glb's JSON chunk (which makes it a .vrm), it is imported back, mapped from the table
and keyed with a generated walk; plus the reader's messages for files that are no VRM."""
import json
import os
import struct
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from harness import MODEL_DIR, Suite, compat, have_generator, native  # noqa: E402
from mathutils import Vector  # noqa: E402

from moddm import generation  # noqa: E402
from moddm.armature import rest_heads  # noqa: E402
from moddm.operators import binding_for  # noqa: E402
from moddm.vrm import VrmError, read_humanoid  # noqa: E402

skeleton = native.Skeleton()
PROMPT = "a person walks forward and waves the right hand"
# The avatar author's table: joint -> (bone name, VRM humanoid bone). Written out here, independent of the preset.
AVATAR = {
    "pelvis": ("腰", "hips"), "spine1": ("背骨", "spine"), "spine2": ("胸", "chest"), "spine3": ("上胸", "upperChest"),
    "neck": ("首", "neck"), "head": ("頭", "head"),
    "left_hip": ("左太もも", "leftUpperLeg"), "left_knee": ("左すね", "leftLowerLeg"), "left_ankle": ("左足首", "leftFoot"),
    "left_foot": ("左つま先", "leftToes"), "right_hip": ("右太もも", "rightUpperLeg"),
    "right_knee": ("右すね", "rightLowerLeg"), "right_ankle": ("右足首", "rightFoot"), "right_foot": ("右つま先", "rightToes"),
    "left_collar": ("左肩", "leftShoulder"), "left_shoulder": ("左上腕", "leftUpperArm"),
    "left_elbow": ("左前腕", "leftLowerArm"), "left_wrist": ("左手", "leftHand"), "right_collar": ("右肩", "rightShoulder"),
    "right_shoulder": ("右上腕", "rightUpperArm"), "right_elbow": ("右前腕", "rightLowerArm"), "right_wrist": ("右手", "rightHand"),
}
# Bones along the chains, as test_retarget.py measures them.
CHAINS = [("spine1", "spine2"), ("spine2", "spine3"), ("spine3", "neck"), ("neck", "head"),
          ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("left_ankle", "left_foot"),
          ("right_hip", "right_knee"), ("right_knee", "right_ankle"), ("right_ankle", "right_foot"),
          ("left_collar", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
          ("right_collar", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist")]


def build_avatar():
    """The reference skeleton at 1.1 times its size under Japanese bone names, with a three-bone coat tail at
    each side behind the hips, going down further than the legs' thighs."""
    data = bpy.data.armatures.new("アバター")
    obj = bpy.data.objects.new("アバター", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    heads = rest_heads(skeleton) * 1.1
    bones = {}
    for j, joint in enumerate(skeleton.joint_names):
        bone = data.edit_bones.new(AVATAR[joint][0])
        child = skeleton.primary_child(j)
        bone.head = Vector(heads[j])
        bone.tail = Vector(heads[child] if child is not None else heads[j] + (0, -0.08, 0.02))
        bones[j] = bone
    for j, bone in bones.items():
        if skeleton.parents[j] >= 0:
            bone.parent = bones[skeleton.parents[j]]
    drops = (0.0, 0.5, 0.7, 0.85)  # below the hips; its second bone starts lower than the knee
    for side, x in (("左", 0.12), ("右", -0.12)):
        parent = bones[0]
        for k in range(3):
            bone = data.edit_bones.new(f"コート{side}{k + 1}")
            bone.head = Vector(heads[0] + (x, 0.12, -drops[k]))
            bone.tail = Vector(heads[0] + (x, 0.14, -drops[k + 1]))
            bone.parent = parent
            parent = bone
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj


def read_glb(path):
    with open(path, "rb") as f:
        data = f.read()
    size = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + size]), data[20 + size:]


def write_glb(path, gltf, rest):
    """A glTF binary: header, the JSON chunk padded with spaces to 4 bytes, then the other chunks unchanged."""
    text = json.dumps(gltf, ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    chunk = struct.pack("<II", len(text), 0x4E4F534A) + text
    with open(path, "wb") as f:
        f.write(struct.pack("<4sII", b"glTF", 2, 12 + len(chunk) + len(rest)) + chunk + rest)


def export_vrm(folder, version):
    """The avatar exported by Blender's glTF exporter, the humanoid table of VRM `version` ("0" or "1") added."""
    obj = build_avatar()
    plain = os.path.join(folder, "avatar.glb")
    for other in bpy.data.objects:
        other.select_set(other == obj)
    assert bpy.ops.export_scene.gltf(filepath=plain, export_format='GLB', use_selection=True) == {'FINISHED'}
    bpy.data.objects.remove(obj)
    gltf, rest = read_glb(plain)
    index = {node.get("name"): i for i, node in enumerate(gltf["nodes"])}
    table = {vrm_bone: index[name] for name, vrm_bone in AVATAR.values()}
    if version == "0":
        extension = {"VRM": {"specVersion": "0.0", "exporterVersion": "moddm-test", "humanoid": {"humanBones": [
            {"bone": vrm_bone, "node": node, "useDefaultValues": True} for vrm_bone, node in table.items()]}}}
    else:
        extension = {"VRMC_vrm": {"specVersion": "1.0", "meta": {"name": "test avatar", "authors": ["moddm"],
                                                                  "licenseUrl": "https://vrm.dev/licenses/1.0/"},
                                  "humanoid": {"humanBones": {vrm_bone: {"node": node} for vrm_bone, node in table.items()}}}}
    gltf.setdefault("extensions", {}).update(extension)
    gltf.setdefault("extensionsUsed", []).extend(extension)
    path = os.path.join(folder, f"avatar_{version}.vrm")
    write_glb(path, gltf, rest)
    return path, plain


_features = {}


def walk():
    if not _features:
        _features["walk"] = generation.generate(generation.Request(PROMPT, seconds=6.0, steps=10, seed=1), MODEL_DIR)[0]
    return _features["walk"]


def directions(binding):
    """Mean angle (degrees) between the rig's bones, head to head, and the generated motion's, over all frames."""
    scene = bpy.context.scene
    features = walk()
    generation.apply_features(scene, binding, features, PROMPT, False)
    target = native.to_blender(generation.decode(features, skeleton, False))
    obj, index = binding.object, {n: j for j, n in enumerate(skeleton.joint_names)}
    errors = []
    for k in range(len(target)):
        scene.frame_set(k + 1)
        heads = {j: np.array(obj.matrix_world @ obj.pose.bones[n].head) for j, n in binding.mapping.items()}
        for a, b in CHAINS:
            rig, motion = heads[index[b]] - heads[index[a]], target[k, index[b]] - target[k, index[a]]
            cos = rig @ motion / np.linalg.norm(rig) / np.linalg.norm(motion)
            errors.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return float(np.mean(errors)), float(np.percentile(errors, 95))


def check_avatar(obj, report, version):
    settings = bpy.context.scene.moddm
    settings.target = obj
    print(f"  VRM {version}: {report}")
    assert "22/22 joints mapped" in report and "missing" not in report, report
    binding = binding_for(obj, settings)
    expected = {skeleton.joint_names.index(joint): name for joint, (name, _) in AVATAR.items()}
    assert binding.mapping == expected and not binding.unmapped, binding.report()
    mean, p95 = directions(binding)
    print(f"  VRM {version}: bone directions mean {mean:.2f} deg, p95 {p95:.2f} deg")
    assert mean < 3.0 and p95 < 10.0, (mean, p95)
    settings.target = None


def test_vrm0_imported():
    """File > Import of a VRM 0.x avatar: the glTF importer brings the rig, the table maps every joint."""
    with tempfile.TemporaryDirectory() as tmp:
        path, _ = export_vrm(tmp, "0")
        assert read_humanoid(path)["leftUpperArm"] == "左上腕"
        assert bpy.ops.moddm.import_vrm(filepath=path) == {'FINISHED'}
        obj = bpy.context.scene.moddm.target
        assert obj is not None and obj.type == 'ARMATURE' and "左上腕" in obj.data.bones
        from moddm.operators import map_from_vrm
        check_avatar(obj, map_from_vrm(obj, path), "0.x")


def test_vrm1_picked_in_bone_map():
    """A VRM 1.0 avatar imported as plain glTF, then 'VRM file...' in the bone-map sub-panel; the user's bone for a
    joint the table lacks is kept."""
    with tempfile.TemporaryDirectory() as tmp:
        path, _ = export_vrm(tmp, "1")
        assert compat.import_gltf(path) == {'FINISHED'}
        obj = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
        settings = bpy.context.scene.moddm
        settings.target = obj
        by_shape = binding_for(obj, settings)  # without the table: no preset's names, so the shape, fooled
        assert by_shape.preset == 'SHAPE' and by_shape.mapping[skeleton.joint_names.index("left_hip")] == "コート左1"
        assert bpy.ops.moddm.vrm_bone_map(filepath=path) == {'FINISHED'}
        from moddm.operators import map_from_vrm, overrides
        assert overrides(obj) == {joint: name for joint, (name, _) in AVATAR.items()}
        check_avatar(obj, map_from_vrm(obj, path), "1.0")


def test_missing_joints_reported():
    """A table without the toes maps 20 joints and names the two it lacks; the user's own pick for one stays."""
    from moddm.operators import map_from_vrm, overrides
    obj = build_avatar()
    obj.moddm_bones.add().joint, obj.moddm_bones[0].bone = "left_foot", "左つま先"
    humanoid = {vrm_bone: name for name, vrm_bone in AVATAR.values() if not vrm_bone.endswith("Toes")}
    report = map_from_vrm(obj, "avatar.vrm", humanoid)
    print(f"  {report}")
    assert "20/22 joints mapped" in report and "left_foot (not in the humanoid table)" in report, report
    assert overrides(obj)["left_foot"] == "左つま先" and "right_foot" not in overrides(obj)


def refused(path, *parts):
    try:
        read_humanoid(path)
    except VrmError as error:
        print(f"  {error}")
        assert path in str(error) and all(part in str(error) for part in parts), (str(error), parts)
        return
    raise AssertionError(f"{path} was read")


def test_reader_refuses_bad_files():
    with tempfile.TemporaryDirectory() as tmp:
        path, plain = export_vrm(tmp, "1")
        with open(path, "rb") as f:
            data = f.read()

        def variant(name, content):
            out = os.path.join(tmp, name)
            with open(out, "wb") as f:
                f.write(content)
            return out
        refused(variant("cut.vrm", data[:len(data) // 2]), "truncated")
        refused(variant("empty.vrm", b""), "0 bytes")
        refused(variant("header.vrm", data[:7]), "shorter than the 12-byte glTF binary header")
        refused(variant("text.vrm", b'{"asset": {"version": "2.0"}}'), "not a glTF binary")
        refused(variant("v1.vrm", data[:4] + struct.pack("<I", 1) + data[8:]), "version 1")
        refused(variant("bin_first.vrm", data[:16] + struct.pack("<I", 0x004E4942) + data[20:]), "not JSON")
        refused(plain, "no humanoid table", "not a VRM avatar")
        gltf, rest = read_glb(path)
        gltf["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"]["hips"]["node"] = 999
        write_glb(os.path.join(tmp, "far.vrm"), gltf, rest)
        refused(os.path.join(tmp, "far.vrm"), "hips names node 999")
        del gltf["extensions"]["VRMC_vrm"]["humanoid"]
        write_glb(os.path.join(tmp, "no_humanoid.vrm"), gltf, rest)
        refused(os.path.join(tmp, "no_humanoid.vrm"), "extensions.VRMC_vrm.humanoid.humanBones is missing")
        refused(os.path.join(tmp, "absent.vrm"), "cannot read")
        # The operator refuses the same way, before importing anything.
        count = len(bpy.data.objects)
        try:
            bpy.ops.moddm.import_vrm(filepath=plain)
            raise AssertionError("a plain glTF was imported as a VRM")
        except RuntimeError as error:
            assert "no humanoid table" in str(error), error
        assert len(bpy.data.objects) == count


suite = Suite("test_vrm")
suite.run(test_reader_refuses_bad_files)
suite.run(test_missing_joints_reported)
for test in (test_vrm0_imported, test_vrm1_picked_in_bone_map):
    if have_generator():
        suite.run(test)
    else:
        suite.skip(test, f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
suite.finish()
