"""Generated motion on third-party humanoid rigs built here: Mixamo names under a 0.01 scale and a 90 degree X
rotation, Unreal names in Z-up centimetres, Rigify metarig names in an A-pose, game-style names no preset knows.
Checks bone directions against the generated joints, planted feet on the rig's own floor, no flips."""
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import addon_utils  # noqa: E402
import numpy as np  # noqa: E402
from harness import MODEL_DIR, Suite, compat, have_generator, native, reset  # noqa: E402
from mathutils import Matrix, Vector  # noqa: E402

from moddm import generation  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

skeleton = native.Skeleton()
PROMPT = "a person walks forward and waves the right hand"
REFERENCE_BLENDER = shutil.which("blender")  # Debian's 3.4.1
J = {name: j for j, name in enumerate(skeleton.joint_names)}

# A humanoid in metres, Blender world axes (Z up, facing -Y), standing on z = 0: joint heads plus the points the
# rigs' extra bones need (toe tips, heels, head top).
_BODY = {
    "pelvis": (0, 0, 0), "spine1": (0, 0.01, 0.10), "spine2": (0, 0.01, 0.22), "spine3": (0, 0, 0.34),
    "neck": (0, 0.01, 0.53), "head": (0, 0, 0.63), "head_top": (0, 0, 0.82),
    "left_collar": (0.03, -0.02, 0.47), "left_shoulder": (0.17, 0.01, 0.47), "left_elbow": (0.45, 0.02, 0.47),
    "left_wrist": (0.71, 0.0, 0.47), "left_hand_tip": (0.80, 0.0, 0.47),
    "left_hip": (0.095, 0.0, -0.07), "left_knee": (0.095, -0.015, -0.51), "left_ankle": (0.095, 0.02, -0.93),
    "left_foot": (0.095, -0.10, -0.985), "left_toe_tip": (0.095, -0.16, -1.01), "left_heel": (0.095, 0.05, -1.01),
}
for _key in list(_BODY):
    if _key.startswith("left_"):
        x, y, z = _BODY[_key]
        _BODY["right_" + _key[5:]] = (-x, y, z)
_BODY = {k: np.array(v, dtype=np.float64) + (0, 0, 1.01) for k, v in _BODY.items()}


def _a_pose(points, degrees=45.0):
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pivot = points[f"{side}_shoulder"].copy()
        turn = np.array(Matrix.Rotation(sign * np.radians(degrees), 3, 'Y'))
        for part in ("elbow", "wrist", "hand_tip"):
            points[f"{side}_{part}"] = pivot + turn @ (points[f"{side}_{part}"] - pivot)


def _sides(table, left, right):
    """Bone names and parents take the rig's side tags, points the body's side names."""
    out = {}
    for key, (head, tail, parent) in table.items():
        for side, tag in ((("left", left), ("right", right)) if "{s}" in key else (("", ""),)):
            def point(p):
                return None if p is None else p.replace("{s}", side)
            out[key.replace("{s}", tag)] = (point(head), point(tail), None if parent is None else parent.replace("{s}", tag))
    return out


# (bone name, head point, tail point, parent bone name); "{s}" is the side.
MIXAMO = _sides({
    "Hips": ("pelvis", "spine1", None), "Spine": ("spine1", "spine2", "Hips"), "Spine1": ("spine2", "spine3", "Spine"),
    "Spine2": ("spine3", "neck", "Spine1"), "Neck": ("neck", "head", "Spine2"), "Head": ("head", "head_top", "Neck"),
    "{s}Shoulder": ("{s}_collar", "{s}_shoulder", "Spine2"), "{s}Arm": ("{s}_shoulder", "{s}_elbow", "{s}Shoulder"),
    "{s}ForeArm": ("{s}_elbow", "{s}_wrist", "{s}Arm"), "{s}Hand": ("{s}_wrist", "{s}_hand_tip", "{s}ForeArm"),
    "{s}UpLeg": ("{s}_hip", "{s}_knee", "Hips"), "{s}Leg": ("{s}_knee", "{s}_ankle", "{s}UpLeg"),
    "{s}Foot": ("{s}_ankle", "{s}_foot", "{s}Leg"), "{s}ToeBase": ("{s}_foot", "{s}_toe_tip", "{s}Foot"),
}, "Left", "Right")
UNREAL = _sides({
    "root": (None, None, None), "pelvis": ("pelvis", "spine1", "root"), "spine_01": ("spine1", "spine2", "pelvis"),
    "spine_02": ("spine2", "spine3", "spine_01"), "spine_03": ("spine3", "neck", "spine_02"),
    "neck_01": ("neck", "head", "spine_03"), "head": ("head", "head_top", "neck_01"),
    "clavicle_{s}": ("{s}_collar", "{s}_shoulder", "spine_03"), "upperarm_{s}": ("{s}_shoulder", "{s}_elbow", "clavicle_{s}"),
    "lowerarm_{s}": ("{s}_elbow", "{s}_wrist", "upperarm_{s}"), "hand_{s}": ("{s}_wrist", "{s}_hand_tip", "lowerarm_{s}"),
    "thigh_{s}": ("{s}_hip", "{s}_knee", "pelvis"), "calf_{s}": ("{s}_knee", "{s}_ankle", "thigh_{s}"),
    "foot_{s}": ("{s}_ankle", "{s}_foot", "calf_{s}"), "ball_{s}": ("{s}_foot", "{s}_toe_tip", "foot_{s}"),
}, "l", "r")
METARIG = _sides({
    "spine": ("pelvis", "spine1", None), "spine.001": ("spine1", "spine2", "spine"),
    "spine.002": ("spine2", "spine3", "spine.001"), "spine.003": ("spine3", "neck", "spine.002"),
    "spine.004": ("neck", "neck_mid", "spine.003"), "spine.005": ("neck_mid", "head", "spine.004"),
    "spine.006": ("head", "head_top", "spine.005"), "pelvis.{s}": ("pelvis", "{s}_hip", "spine"),
    "breast.{s}": ("{s}_collar", "{s}_breast", "spine.003"),
    "shoulder.{s}": ("{s}_collar", "{s}_shoulder", "spine.003"), "upper_arm.{s}": ("{s}_shoulder", "{s}_elbow", "shoulder.{s}"),
    "forearm.{s}": ("{s}_elbow", "{s}_wrist", "upper_arm.{s}"), "hand.{s}": ("{s}_wrist", "{s}_hand_tip", "forearm.{s}"),
    "thigh.{s}": ("{s}_hip", "{s}_knee", "spine"), "shin.{s}": ("{s}_knee", "{s}_ankle", "thigh.{s}"),
    "foot.{s}": ("{s}_ankle", "{s}_foot", "shin.{s}"), "toe.{s}": ("{s}_foot", "{s}_toe_tip", "foot.{s}"),
    "heel.02.{s}": ("{s}_heel", "{s}_heel_out", "foot.{s}"),
}, "L", "R")
GAME = _sides({
    "Hips": ("pelvis", "spine1", None), "Abdomen": ("spine1", "spine3", "Hips"), "Torso": ("spine3", "neck", "Abdomen"),
    "Neck": ("neck", "head", "Torso"), "Head": ("head", "head_top", "Neck"),
    "Shoulder.{s}": ("{s}_collar", "{s}_shoulder", "Torso"), "UpperArm.{s}": ("{s}_shoulder", "{s}_elbow", "Shoulder.{s}"),
    "LowerArm.{s}": ("{s}_elbow", "{s}_wrist", "UpperArm.{s}"), "Hand.{s}": ("{s}_wrist", "{s}_hand_tip", "LowerArm.{s}"),
    "UpperLeg.{s}": ("{s}_hip", "{s}_knee", "Hips"), "LowerLeg.{s}": ("{s}_knee", "{s}_ankle", "UpperLeg.{s}"),
    "Foot.{s}": ("{s}_ankle", "{s}_foot", "LowerLeg.{s}"), "Toe.{s}": ("{s}_foot", "{s}_toe_tip", "Foot.{s}"),
}, "L", "R")
# Unreal Engine 4's SK_Mannequin as it reaches Blender: under the root also the IK bones (ik_foot_root, ik_foot_*,
# ik_hand_root, ik_hand_gun, ik_hand_*), twist bones on the limbs, the foot's ball as the last bone of the leg.
UE4_MANNEQUIN = _sides({
    **{name: bone for name, bone in UNREAL.items()},
    "ik_foot_root": (None, None, "root"), "ik_foot_{s}": ("{s}_ankle", "{s}_foot", "ik_foot_root"),
    "ik_hand_root": (None, None, "root"), "ik_hand_gun": ("right_wrist", "right_hand_tip", "ik_hand_root"),
    "ik_hand_{s}": ("{s}_wrist", "{s}_hand_tip", "ik_hand_gun"),
    "thigh_twist_01_{s}": ("{s}_thigh_mid", "{s}_knee", "thigh_{s}"),
    "calf_twist_01_{s}": ("{s}_calf_mid", "{s}_ankle", "calf_{s}"),
    "upperarm_twist_01_{s}": ("{s}_upperarm_mid", "{s}_elbow", "upperarm_{s}"),
    "lowerarm_twist_01_{s}": ("{s}_lowerarm_mid", "{s}_wrist", "lowerarm_{s}"),
}, "l", "r")
# The mannequin's feet: the ankle 13 cm up over a long heel, the ball 3.5 cm up, so the foot bone points steeply down.
UE4_FEET = {f"{side}_{part}": np.array((sign * x, y, z)) for side, sign in (("left", 1.0), ("right", -1.0))
            for part, (x, y, z) in (("ankle", (0.095, 0.03, 0.13)), ("foot", (0.10, -0.10, 0.035)),
                                    ("toe_tip", (0.10, -0.17, 0.035)), ("heel", (0.095, 0.08, 0.0)))}


def skin_feet(obj, foot_bones):
    """A box for each foot of the rig, from its heel to past its toes and from the floor to the ankle, skinned to
    the foot bones (foot_bones: per side, (ankle bone, ball bone)): the vertices behind the ball to the first."""
    units = float(obj["units"])
    for ankle_name, ball_name in foot_bones:
        ankle, ball = (np.array(obj.matrix_world @ obj.data.bones[n].head_local) for n in (ankle_name, ball_name))
        xs, ys, zs = (ankle[0] - 0.045 * units, ankle[0] + 0.045 * units), (ball[1] - 0.06 * units, ankle[1] + 0.06 * units), (0.0, ankle[2])
        corners = [(x, y, z) for x in xs for y in ys for z in zs]
        faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        data = bpy.data.meshes.new(f"foot {ankle_name}")
        data.from_pydata(corners, [], faces)
        mesh = bpy.data.objects.new(f"foot {ankle_name}", data)
        bpy.context.scene.collection.objects.link(mesh)
        groups = {name: mesh.vertex_groups.new(name=name) for name in (ankle_name, ball_name)}
        for i, corner in enumerate(corners):
            groups[ankle_name if corner[1] > ball[1] else ball_name].add([i], 1.0, 'REPLACE')
        mesh.modifiers.new("Armature", 'ARMATURE').object = obj
    return obj


def mesh_soles(obj, contact, frames):
    """Per planted frame, the lowest vertex of the meshes skinned to obj (the planted feet's soles: every vertex
    below the ankle) above their lowest point at rest, in metres; None without such meshes."""
    meshes = [m for m in bpy.data.objects if m.type == 'MESH' and any(
        mod.type == 'ARMATURE' and mod.object == obj for mod in m.modifiers)]
    if not meshes:
        return None
    units, scene = float(obj["units"]), bpy.context.scene
    side_of = {m: "left" if (m.matrix_world @ m.data.vertices[0].co).x > obj.matrix_world.translation.x else "right"
               for m in meshes}
    rest = min((m.matrix_world @ v.co).z for m in meshes for v in m.data.vertices)
    heights = []
    for k in range(frames):
        scene.frame_set(k + 1)
        planted = {side for side, channels in (("left", (0, 1)), ("right", (2, 3))) if contact[k, list(channels)].any()}
        if not planted:
            continue
        depsgraph = bpy.context.evaluated_depsgraph_get()
        low = []
        for m in meshes:
            if side_of[m] in planted:
                evaluated = m.evaluated_get(depsgraph)
                low += [(evaluated.matrix_world @ v.co).z for v in evaluated.to_mesh().vertices]
                evaluated.to_mesh_clear()
        heights.append((min(low) - rest) / units)
    return np.array(heights)


# A game rig whose feet are IK targets under the root bone, not under the shins, with knee pole targets.
IK_FEET = _sides({
    "Root": (None, None, None), **{name: bone for name, bone in GAME.items() if not name.startswith("Toe")},
    "Hips": ("pelvis", "spine1", "Root"), "Foot.{s}": ("{s}_ankle", "{s}_foot", "Root"),
    "PoleTarget.{s}": ("{s}_pole", "{s}_pole_tip", "Root"),
}, "L", "R")
VRM = _sides({
    "Root": (None, None, None), "J_Bip_C_Hips": ("pelvis", "spine1", "Root"),
    "J_Bip_C_Spine": ("spine1", "spine2", "J_Bip_C_Hips"), "J_Bip_C_Chest": ("spine2", "spine3", "J_Bip_C_Spine"),
    "J_Bip_C_UpperChest": ("spine3", "neck", "J_Bip_C_Chest"), "J_Bip_C_Neck": ("neck", "head", "J_Bip_C_UpperChest"),
    "J_Bip_C_Head": ("head", "head_top", "J_Bip_C_Neck"),
    "J_Bip_{s}_Shoulder": ("{s}_collar", "{s}_shoulder", "J_Bip_C_UpperChest"),
    "J_Bip_{s}_UpperArm": ("{s}_shoulder", "{s}_elbow", "J_Bip_{s}_Shoulder"),
    "J_Bip_{s}_LowerArm": ("{s}_elbow", "{s}_wrist", "J_Bip_{s}_UpperArm"),
    "J_Bip_{s}_Hand": ("{s}_wrist", "{s}_hand_tip", "J_Bip_{s}_LowerArm"),
    "J_Bip_{s}_UpperLeg": ("{s}_hip", "{s}_knee", "J_Bip_C_Hips"), "J_Bip_{s}_LowerLeg": ("{s}_knee", "{s}_ankle", "J_Bip_{s}_UpperLeg"),
    "J_Bip_{s}_Foot": ("{s}_ankle", "{s}_foot", "J_Bip_{s}_LowerLeg"), "J_Bip_{s}_ToeBase": ("{s}_foot", "{s}_toe_tip", "J_Bip_{s}_Foot"),
}, "L", "R")


def build_rig(name, table, prefix="", size=1.0, units=1.0, scale=1.0, rotation=(0.0, 0.0, 0.0),
              location=(0.0, 0.0, 0.0), a_pose=False, tails_across=False, body=None):
    """An armature from a bone table. size: the character's size against _BODY; units: world units per metre
    (100: a Z-up centimetre scene); scale / rotation / location: the object's transform (the armature data is
    in units / scale); tails_across: tails as an FBX import without automatic bone orientation leaves an engine's
    bones, across the limb (the engine's bone axis is another), so only the heads are where the joints are; body:
    points replacing _BODY's (metres, standing on z = 0)."""
    points = {k: v * size for k, v in dict(_BODY, **(body or {})).items()}
    for side in ("left", "right"):
        points[f"{side}_heel_out"] = points[f"{side}_heel"] + (0, -0.05 * size, 0)
        points[f"{side}_breast"] = points[f"{side}_collar"] + (0.05 * size, -0.15 * size, -0.1 * size)
        points[f"{side}_pole"] = points[f"{side}_knee"] + (0, -0.5 * size, 0)
        points[f"{side}_pole_tip"] = points[f"{side}_pole"] + (0, 0, 0.1 * size)
        for limb, a, b in (("thigh", "hip", "knee"), ("calf", "knee", "ankle"), ("upperarm", "shoulder", "elbow"),
                           ("lowerarm", "elbow", "wrist")):
            points[f"{side}_{limb}_mid"] = 0.5 * (points[f"{side}_{a}"] + points[f"{side}_{b}"])
    points["neck_mid"] = 0.5 * (points["neck"] + points["head"])
    if a_pose:
        _a_pose(points)
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    obj.scale = (scale,) * 3
    obj.rotation_euler = rotation
    obj.location = location
    bpy.context.view_layer.update()
    to_data = np.linalg.inv(np.array(obj.matrix_world))

    def local(point):
        world = np.append(np.asarray(point) * units, 1.0)
        world[:3] += np.asarray(location)
        return Vector((to_data @ world)[:3])

    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    bones = {}
    for i, (bone_name, (head, tail, _)) in enumerate(table.items()):
        bone = data.edit_bones.new(prefix + bone_name)
        if head is None:  # a root bone on the floor
            bone.head, bone.tail = local((0, 0, 0)), local((0, 0.2 * size, 0))
        elif tails_across:
            along = points[tail] - points[head]
            across = np.cross(along, (0.0, 0.0, 1.0) if abs(along[2]) < 0.9 * np.linalg.norm(along) else (0.0, 1.0, 0.0))
            bone.head = local(points[head])
            bone.tail = local(points[head] + across / np.linalg.norm(across) * 0.5 * np.linalg.norm(along))
        else:
            bone.head, bone.tail = local(points[head]), local(points[tail])
        bone.roll = 0.37 * i
        bones[bone_name] = bone
    for bone_name, (_, _, parent) in table.items():
        if parent is not None:
            bone = bones[bone_name]
            bone.parent = bones[parent]
            bone.use_connect = (bone.head - bones[parent].tail).length < 1e-6 * units and parent != "root"
    bpy.ops.object.mode_set(mode='OBJECT')
    obj["units"] = units
    return obj


def rigify_metarig():
    """Blender's own human metarig (Rigify's bundled add-on), as a user adds it."""
    addon_utils.enable("rigify", default_set=True)
    assert bpy.ops.object.armature_human_metarig_add() == {'FINISHED'}
    obj = bpy.context.view_layer.objects.active
    obj["units"] = 1.0
    return obj


def rigify_generated():
    """The rig Rigify generates from its human metarig (DEF- bones following FK and IK controls)."""
    metarig = rigify_metarig()
    assert bpy.ops.pose.rigify_generate() == {'FINISHED'}
    obj = metarig.data.rigify_target_rig
    bpy.data.objects.remove(metarig)
    obj["units"] = 1.0
    return obj


def rigify_deform_only():
    """A generated Rigify rig as a game engine gets it: an FBX export of its deform (DEF-) bones only (and the bones
    they hang from), read back: no constraints, no IK or FK controls of the limbs."""
    import tempfile
    rig = rigify_generated()
    for obj in list(bpy.context.scene.objects):
        obj.select_set(obj == rig)
    bpy.context.view_layer.objects.active = rig
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "deform_only.fbx")
        assert bpy.ops.export_scene.fbx(filepath=path, use_selection=True, object_types={'ARMATURE'},
                                        use_armature_deform_only=True, add_leaf_bones=False) == {'FINISHED'}
        bpy.data.objects.remove(rig)
        assert bpy.ops.import_scene.fbx(filepath=path) == {'FINISHED'}
    obj = next(o for o in bpy.context.selected_objects if o.type == 'ARMATURE')
    assert not any(pose_bone.constraints for pose_bone in obj.pose.bones) and "thigh_fk.L" not in obj.data.bones
    obj["units"] = 1.0
    return obj


def rigify_def_bones_alone():
    """The deform-only export as game-engine export scripts leave it: DEF- bones alone, each parented to its nearest
    DEF- ancestor."""
    obj = rigify_deform_only()
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    bones = obj.data.edit_bones
    for bone in list(bones):
        if not bone.name.startswith("DEF-"):
            parent = bone.parent
            while parent is not None and not parent.name.startswith("DEF-"):
                parent = parent.parent
            for child in bone.children:
                child.use_connect = False
                child.parent = parent
            bones.remove(bone)
    bpy.ops.object.mode_set(mode='OBJECT')
    assert all(b.name.startswith("DEF-") for b in obj.data.bones)
    return obj


def deform_bones(obj):
    """A generated Rigify rig's DEF- bone for each joint, what its mesh follows."""
    from moddm.retarget import presets
    names = presets()["RIGIFY"]["joints"]
    return {J[joint]: next(b for b in bones if b.startswith("DEF-")) for joint, bones in names.items()}


RIGS = {
    "mixamo": lambda: build_rig("mixamo", MIXAMO, prefix="mixamorig:", size=1.05, scale=0.01, units=1.0,
                                rotation=(np.pi / 2, 0.0, 0.0)),
    "unreal": lambda: build_rig("unreal", UNREAL, size=0.95, units=100.0),
    "metarig": lambda: build_rig("metarig", METARIG, size=0.9, a_pose=True, location=(0.4, 0.3, 0.0)),
    "game": lambda: build_rig("game", GAME, size=1.3, location=(0.0, 0.0, 0.25)),
    "rigify metarig": rigify_metarig,
    "rigify generated": rigify_generated,
    "vrm": lambda: build_rig("vrm", VRM, size=0.85, location=(-0.6, 0.2, 0.0)),
    "ue4 mannequin": lambda: skin_feet(build_rig("SK_Mannequin", UE4_MANNEQUIN, size=1.0, units=100.0,
                                                 tails_across=True, body=UE4_FEET),
                                       [("foot_l", "ball_l"), ("foot_r", "ball_r")]),
    "ik feet": lambda: build_rig("robot", IK_FEET, size=1.1, location=(0.3, 0.0, 0.0)),
    "rigify deform only": rigify_deform_only,
    "rigify DEF- bones alone": rigify_def_bones_alone,
}

_features = {}


def generated():
    if "walk" not in _features:
        request = generation.Request(PROMPT, seconds=6.0, steps=10, seed=1)
        _features["walk"] = generation.generate(request, MODEL_DIR)[0]
    return _features["walk"]


def keyed_joints():
    """{rig: world positions (frames, mapped joints, 3) in metres} of the generated walk keyed, with the foot cleanup,
    onto the reference armature, the Mixamo-named and the Unreal-named rig."""
    from moddm.armature import create_reference_armature
    builders = {"reference": lambda: create_reference_armature(bpy.context, mannequin=False),
                "mixamo": RIGS["mixamo"], "unreal": RIGS["unreal"]}
    out = {}
    for rig, build in builders.items():
        reset()
        binding = RigBinding(build())
        generation.apply_features(bpy.context.scene, binding, generated(), PROMPT, True)
        names = [binding.mapping[j] for j in sorted(binding.mapping)]
        scene = bpy.context.scene
        frames = []
        for frame in range(scene.frame_start, scene.frame_end + 1):
            scene.frame_set(frame)
            frames.append(pose_points(binding.object, names)[0::2])  # the heads
        out[rig] = np.array(frames) / (100.0 if rig == "unreal" else 1.0)  # RIGS: the Unreal rig is in centimetres
    return out


def test_same_motion_as_blender_3_4():
    """This release keys the same joints as Debian's Blender 3.4.1, which the add-on was first made on, for the
    same prompt and seed: 3.4.1 runs this file with --record and writes its own."""
    here = keyed_joints()
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "joints.npz")
        result = subprocess.run([REFERENCE_BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "-P",
                                 os.path.abspath(__file__), "--", "--record", path],
                                # os.environ as the process started: bpy sets its own OCIO config in the C one
                                capture_output=True, text=True, timeout=600, env=dict(os.environ))
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
        reference = dict(np.load(path))
    for rig, joints in here.items():
        error = np.linalg.norm(joints - reference[rig], axis=-1).max()
        print(f"  {rig}: {joints.shape[0]} frames, {joints.shape[1]} joints, largest difference from 3.4.1 "
              f"{error * 1000:.4f} mm")
        assert error < 0.001, (rig, error)


def foot_bones(obj, bone):
    """A foot: the ankle's bone and every bone under it."""
    out = [bone]
    for child in bone.children:
        out += foot_bones(obj, child)
    return out


def pose_points(obj, names):
    m = obj.matrix_world
    return np.array([tuple(m @ p) for n in names for p in (obj.pose.bones[n].head, obj.pose.bones[n].tail)])


def rest_points(obj, names):
    m = obj.matrix_world
    return np.array([tuple(m @ p) for n in names for p in (obj.data.bones[n].head_local, obj.data.bones[n].tail_local)])


def angle(a, b):
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# Bones along the chains (the pelvis and chest branches keep the rig's own geometry).
CHAIN_BONES = [(J[a], J[b]) for a, b in (
    ("spine1", "spine2"), ("spine2", "spine3"), ("spine3", "neck"), ("neck", "head"),
    ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("left_ankle", "left_foot"),
    ("right_hip", "right_knee"), ("right_knee", "right_ankle"), ("right_ankle", "right_foot"),
    ("left_collar", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
    ("right_collar", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"))]


def measure(rig, foot_contacts, measured=None):
    """Keys the generated walk onto a freshly built rig; returns a dict of figures. measured(obj): the bones
    measured per joint, if not the mapped ones."""
    obj = RIGS[rig]()
    features = generated()
    binding = RigBinding(obj, 'AUTO')
    scene = bpy.context.scene
    action = generation.apply_features(scene, binding, features, PROMPT, foot_contacts)
    joints = generation.decode(features, skeleton, False)  # the generated motion itself
    target = native.to_blender(joints)
    contact = np.asarray(features)[:, native.feature_slice("foot_contact")] > 0.5
    frames = len(joints)
    mapped = measured(obj) if measured else dict(binding.mapping)
    feet = {side: [b.name for b in foot_bones(obj, obj.data.bones[mapped[J[f"{side}_ankle"]]])]
            for side in ("left", "right")}
    floor = min(rest_points(obj, names)[:, 2].min() for names in feet.values())
    units = float(obj["units"])
    errors, lowest, turns = [], [], []
    previous = None
    for k in range(frames):
        scene.frame_set(k + 1)
        heads = {j: np.array(obj.matrix_world @ obj.pose.bones[n].head) for j, n in mapped.items()}
        for j, c in CHAIN_BONES:
            # The rig's bone from j to its next mapped joint along the chain against the motion's.
            if j in heads and c in heads:
                errors.append(angle(heads[c] - heads[j], target[k, c] - target[k, j]))
        planted = [side for side, channels in (("left", (0, 1)), ("right", (2, 3))) if contact[k, list(channels)].any()]
        if planted:
            lowest.append(min(pose_points(obj, feet[side])[:, 2].min() for side in planted) - floor)
        rotations = {n: obj.pose.bones[n].matrix.to_quaternion() for n in binding.mapping.values()}
        if previous is not None:
            turns.append(max(np.degrees(min(a, 2 * np.pi - a)) for a in
                             (previous[n].rotation_difference(q).angle for n, q in rotations.items())))
        previous = rotations
    per_bone = np.array(errors).reshape(frames, -1).mean(axis=0)
    worst_bone = per_bone.max()
    pairs = [(j, c) for j, c in CHAIN_BONES if j in mapped and c in mapped]
    print("  worst bones: " + ", ".join(f"{skeleton.joint_names[pairs[i][0]]}->{skeleton.joint_names[pairs[i][1]]} "
                                        f"{per_bone[i]:.2f}" for i in np.argsort(per_bone)[::-1][:3]))
    errors, lowest = np.array(errors), np.array(lowest) / units
    signs = []
    curves = compat.action_fcurves(action)
    for curve in curves:
        if curve.data_path.endswith("rotation_quaternion") and curve.array_index == 0:
            group = [c for c in curves if c.data_path == curve.data_path]
            q = np.array([[p.co[1] for p in c.keyframe_points] for c in sorted(group, key=lambda c: c.array_index)]).T
            signs.append(np.sum(q[1:] * q[:-1], -1).min())
    soles = mesh_soles(obj, contact, frames)
    if soles is not None:
        print(f"  {rig}: planted soles above the floor median {np.median(soles) * 100:.2f} cm, |p95| "
              f"{np.percentile(np.abs(soles), 95) * 100:.2f} cm, lowest {soles.min() * 100:.1f} cm")
    out = dict(rig=rig, soles=soles, mean=errors.mean(), p95=np.percentile(errors, 95), max=errors.max(),
               floor_median=np.median(lowest), floor_p95=np.percentile(np.abs(lowest), 95),
               floor_min=lowest.min(), floor_max=lowest.max(), turn=max(turns), sign=min(signs), worst_bone=worst_bone, binding=binding)
    print(f"  {rig} (cleanup {'on' if foot_contacts else 'off'}): directions mean {out['mean']:.2f} deg, p95 "
          f"{out['p95']:.2f}, max {out['max']:.1f}, worst bone's mean {worst_bone:.2f}; planted foot above floor median {out['floor_median'] * 100:.2f} cm, "
          f"|p95| {out['floor_p95'] * 100:.2f} cm, range {out['floor_min'] * 100:.1f}..{out['floor_max'] * 100:.1f} cm; "
          f"largest frame-to-frame turn {out['turn']:.1f} deg")
    return out


def check(out, cleanup):
    assert out["mean"] < (5.0 if cleanup else 3.0) and out["worst_bone"] < 5.0, out
    if not cleanup:
        assert out["p95"] < 10.0, out
    assert abs(out["floor_median"]) < 0.01, out
    assert out["turn"] < 60.0 and out["sign"] >= 0.0, out


def check_strictly(out, cleanup):
    """Third-party rigs with the cleanup on or off: bone directions within 3 degrees on average and 10 at the 95th
    percentile, the lowest planted foot on the floor, frame by frame with the cleanup (the sole of the mesh on the
    feet where there is one, the foot bones then within 1 cm), no flips."""
    assert out["mean"] < 3.0 and out["p95"] < 10.0, out
    soles = out["soles"]
    if soles is None:
        assert abs(out["floor_median"]) < 0.01 and (not cleanup or out["floor_p95"] < 0.01), out
    else:
        assert abs(np.median(soles)) < 0.01 and (not cleanup or np.percentile(np.abs(soles), 95) < 0.01), out
        assert abs(out["floor_median"]) < 0.01, out
    assert out["turn"] < 60.0 and out["sign"] >= 0.0, out


def test_ue4_mannequin():
    """Unreal Engine 4's mannequin as Blender imports it: Z-up centimetres, IK and twist bones, tails across the
    limbs."""
    for cleanup in (False, True):
        out = measure("ue4 mannequin", cleanup)
        assert out["binding"].preset == "UNREAL" and not out["binding"].unmapped, out["binding"].report()
        check_strictly(out, cleanup)


def test_rigify_deform_only():
    """A generated Rigify rig exported with its deform bones only (what reaches game engines) maps by the Rigify
    names and takes the motion as the metarig does."""
    for rig in ("rigify deform only", "rigify DEF- bones alone"):
        for cleanup in (False, True):
            out = measure(rig, cleanup)
            assert out["binding"].preset == "RIGIFY" and not out["binding"].unmapped, out["binding"].report()
            check_strictly(out, cleanup)


def test_ik_feet_under_the_root():
    """A game rig whose feet hang from the root (IK targets, with pole targets) maps by shape: the legs are keyed
    and each foot bone is placed and turned where its shin ends, so the mesh on it follows the ankle."""
    scene = bpy.context.scene
    for cleanup in (False, True):
        out = measure("ik feet", cleanup)
        binding = out["binding"]
        assert binding.preset == "SHAPE", binding.preset
        for joint, bone in (("left_knee", "LowerLeg.L"), ("left_ankle", "Foot.L"), ("right_ankle", "Foot.R"),
                            ("pelvis", "Hips")):
            assert binding.mapping.get(J[joint]) == bone, (joint, binding.mapping.get(J[joint]))
        check_strictly(out, cleanup)
        obj = binding.object
        units, gaps = float(obj["units"]), []
        first, last = readback_frames(obj.animation_data.action)
        for frame in range(first, last + 1):
            scene.frame_set(frame)
            for side in "LR":
                foot, shin = obj.pose.bones[f"Foot.{side}"], obj.pose.bones[f"LowerLeg.{side}"]
                gaps.append((obj.matrix_world @ foot.head - obj.matrix_world @ shin.tail).length / units)
        print(f"  ik feet (cleanup {'on' if cleanup else 'off'}): foot head to shin end at most {max(gaps) * 100:.2f} cm")
        assert max(gaps) < 0.01, max(gaps)
        keyed = {c.data_path.split('"')[1] for c in compat.action_fcurves(obj.animation_data.action)}
        assert "Foot.L" in keyed and "PoleTarget.L" not in keyed and "Root" not in keyed, keyed


def test_mixamo_scaled_rotated():
    check(measure("mixamo", False), False)


def test_unreal_centimetres():
    check(measure("unreal", False), False)


def test_metarig_a_pose():
    check(measure("metarig", False), False)


def test_cleanup_keeps_limbs():
    """With the foot cleanup on (the default) the limbs still follow the motion and planted feet stand on the
    floor frame by frame, not only on average."""
    for rig in ("mixamo", "unreal", "metarig"):
        out = measure(rig, True)
        check(out, True)
        assert out["floor_p95"] < 0.01, out


def test_game_rig_mapped_by_shape():
    out = measure("game", False)
    binding = out["binding"]
    assert binding.preset == "SHAPE", binding.preset
    expected = {"pelvis": "Hips", "spine1": "Abdomen", "spine3": "Torso", "neck": "Neck", "head": "Head",
                "left_hip": "UpperLeg.L", "left_knee": "LowerLeg.L", "left_ankle": "Foot.L", "left_foot": "Toe.L",
                "right_hip": "UpperLeg.R", "right_ankle": "Foot.R", "left_collar": "Shoulder.L",
                "left_shoulder": "UpperArm.L", "left_elbow": "LowerArm.L", "left_wrist": "Hand.L",
                "right_collar": "Shoulder.R", "right_wrist": "Hand.R"}
    for joint, bone in expected.items():
        assert binding.mapping.get(J[joint]) == bone, (joint, binding.mapping.get(J[joint]))
    assert binding.unmapped == ["spine2"], binding.unmapped
    check(out, False)


def test_shape_maps_known_rigs_too():
    """By shape alone (names ignored) the preset rigs map as their names do."""
    from moddm.retarget import find_mapping
    for rig in ("mixamo", "unreal", "metarig"):
        obj = RIGS[rig]()
        by_name, _, _ = find_mapping(obj.data.bones.keys(), 'AUTO', skeleton)
        by_shape, used, _ = find_mapping(obj.data.bones.keys(), 'SHAPE', skeleton, list(obj.data.bones),
                                         np.array(obj.matrix_world))
        assert used == 'SHAPE' and by_shape == by_name, (rig, {j: (by_name.get(j), by_shape.get(j)) for j in
                                                               set(by_name) | set(by_shape)
                                                               if by_name.get(j) != by_shape.get(j)})
        bpy.data.objects.remove(obj)


def refusal(obj, accepted, preset='AUTO'):
    """The message binding obj under a preset is refused with; `accepted` is the failure if it is not."""
    try:
        RigBinding(obj, preset)
    except generation.ModdmError as error:
        print(f"  {error}")
        return str(error)
    raise AssertionError(accepted)


def test_rigify_metarig():
    """Rigify's human metarig takes the motion like the other rigs."""
    check(measure("rigify metarig", False), False)


def test_rigify_generated_rig():
    """The rig Rigify generates from its metarig is keyed on its FK controls, its IK/FK switches keyed to FK on the
    new action; its DEF- bones (what the mesh follows) take the motion's directions, collar -> shoulder included."""
    out = measure("rigify generated", False, deform_bones)
    binding = out["binding"]
    assert binding.preset == "RIGIFY_GENERATED", binding.preset
    assert binding.mapping[J["left_shoulder"]] == "upper_arm_fk.L" and binding.mapping[0] == "torso"
    assert binding.followers == ["spine_fk"]
    obj = binding.object
    action = obj.animation_data.action
    switches = {c.data_path: c.keyframe_points[0].co[1] for c in compat.action_fcurves(action)
                if c.data_path.endswith('"]')}
    for limb in ("upper_arm_parent.L", "upper_arm_parent.R", "thigh_parent.L", "thigh_parent.R"):
        assert switches[f'pose.bones["{limb}"]["IK_FK"]'] == 1.0, switches
        assert obj.pose.bones[limb]["IK_FK"] == 1.0
    check(out, False)
    assert out["mean"] < 1.5, out
    # Choosing the DEF- names is refused, with the preset to use.
    message = refusal(obj, "a generated Rigify rig's constrained DEF- bones were accepted", 'RIGIFY')
    assert "follow other bones through constraints" in message and "Rigify (generated rig)" in message
    cleaned = measure("rigify generated", True, deform_bones)
    check(cleaned, True)


def test_vrm_names():
    """A VRoid/VRM avatar's J_Bip_* bones map by the VRM preset and take the motion like the other rigs."""
    out = measure("vrm", False)
    assert out["binding"].preset == "VRM" and not out["binding"].unmapped, out["binding"].report()
    check(out, False)


def test_presets_from_the_module():
    """The add-on's presets are the native ones (native/data/presets), not a copy of its own."""
    from moddm import retarget
    table = retarget.presets()
    for key in ("REFERENCE", "MIXAMO", "RIGIFY", "RIGIFY_GENERATED", "UNREAL", "VRM"):
        assert key in table, sorted(table)
    assert table["VRM"]["joints"]["left_hip"][0] == "J_Bip_L_UpperLeg"
    assert not os.path.exists(os.path.join(os.path.dirname(retarget.__file__), "presets"))
    ids = [item[0] for item in retarget.preset_items()]
    assert ids[0] == 'AUTO' and 'SHAPE' in ids and 'USER' in ids and 'RIGIFY_GENERATED' in ids


def _preset_error(tmp, text):
    from moddm.retarget import read_preset
    path = os.path.join(tmp, "preset.json")
    with open(path, "w") as f:
        f.write(text)
    try:
        read_preset(path)
    except generation.ModdmError as error:
        print(f"  {error}")
        return str(error)
    raise AssertionError(f"accepted: {text}")


def test_user_preset_validated():
    """A user's preset file is read by the native reader, its mistakes named."""
    import tempfile
    from moddm.retarget import read_preset
    with tempfile.TemporaryDirectory() as tmp:
        assert "unknown joint 'hipz'" in _preset_error(tmp, '{"joints": {"hipz": {"joints": ["Hips"]}}}')
        assert "pelvis" in _preset_error(tmp, '{"joints": {"hipz": {"joints": ["Hips"]}}}')  # lists the joints
        assert "joints.pelvis.joints must be a list of names" in _preset_error(tmp, '{"joints": {"pelvis": {"joints": "Hips"}}}')
        assert "unknown key 'jionts'" in _preset_error(tmp, '{"jionts": {}}')
        assert "not valid JSON" in _preset_error(tmp, '{"joints": {"pelvis": ')
        assert ".t must be a number" in _preset_error(tmp, '{"joints": {"spine2": {"between": ["spine1", "spine3"]}}}')
        assert "turns_with" in _preset_error(tmp, '{"joints": {"pelvis": {"joints": ["a"]}}, "followers": [{"bone": "b", "turns_with": "tail"}]}')
        try:
            read_preset(os.path.join(tmp, "missing.json"))
            raise AssertionError("a missing file was read")
        except generation.ModdmError as error:
            assert "cannot read the rig preset file" in str(error), error
        # A valid file maps the rig through the panel's 'Own preset file'.
        from moddm.operators import binding_for
        obj = RIGS["game"]()
        path = os.path.join(tmp, "game.json")
        with open(path, "w") as f:
            f.write('{"label": "Game", "joints": {' + ", ".join(
                f'"{joint}": {{"joints": ["{bone}"]}}' for joint, bone in (
                    ("pelvis", "Hips"), ("spine1", "Abdomen"), ("spine3", "Torso"), ("neck", "Neck"), ("head", "Head"),
                    ("left_hip", "UpperLeg.L"), ("left_knee", "LowerLeg.L"), ("left_ankle", "Foot.L"),
                    ("right_hip", "UpperLeg.R"), ("right_knee", "LowerLeg.R"), ("right_ankle", "Foot.R"))) + '}}')
        settings = bpy.context.scene.moddm
        settings.user_preset, settings.rig_preset = path, 'USER'
        binding = binding_for(obj, settings)
        settings.rig_preset = 'AUTO'
        assert binding.preset == path and binding.mapping[J["left_knee"]] == "LowerLeg.L", binding.report()
        assert "left_wrist" in binding.unmapped


def test_bone_map_override_saved_as_preset():
    """A bone the preset misses is picked in the panel's bone map (kept on the rig) and saved as a preset, which
    then maps the rig alone."""
    import tempfile
    from moddm.operators import binding_for
    obj = RIGS["vrm"]()
    obj.data.bones["J_Bip_L_Hand"].name = "HandL_custom"
    settings = bpy.context.scene.moddm
    settings.target, settings.rig_preset = obj, 'VRM'
    assert binding_for(obj, settings).unmapped == ["left_wrist"]
    assert bpy.ops.moddm.bone_map(mode='EDIT') == {'FINISHED'} and len(obj.moddm_bones) == skeleton.count
    next(item for item in obj.moddm_bones if item.joint == "left_wrist").bone = "HandL_custom"
    binding = binding_for(obj, settings)
    assert not binding.unmapped and binding.mapping[J["left_wrist"]] == "HandL_custom"
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "my_avatar.json")
        assert bpy.ops.moddm.save_rig_preset(filepath=path) == {'FINISHED'}
        assert settings.rig_preset == 'USER' and settings.user_preset == path
        assert bpy.ops.moddm.bone_map(mode='CLEAR') == {'FINISHED'} and not len(obj.moddm_bones)
        again = binding_for(obj, settings)
        assert again.mapping == binding.mapping, (again.mapping, binding.mapping)
    settings.rig_preset, settings.target = 'AUTO', None


def _curves(action):
    return {(c.data_path, c.array_index): [tuple(p.co) for p in c.keyframe_points]
            for c in compat.action_fcurves(action)}


def test_retarget_action():
    """A Mixamo character's action is put onto a VRM avatar as a new action, the source left untouched: the avatar's
    bones point where the character's do, frame by frame."""
    source, target = RIGS["mixamo"](), RIGS["vrm"]()
    scene = bpy.context.scene
    generation.apply_features(scene, RigBinding(source, 'AUTO'), generated(), PROMPT, False)
    clip = source.animation_data.action
    before = _curves(clip)
    settings = scene.moddm
    settings.target, settings.retarget_source = target, source
    assert bpy.ops.moddm.retarget_action() == {'FINISHED'}
    assert source.animation_data.action == clip and _curves(clip) == before
    action = target.animation_data.action
    assert action is not None and action != clip and action.name.startswith(clip.name), action
    assert readback_frames(action) == readback_frames(clip)
    from moddm.operators import binding_for
    a, b = binding_for(source, settings, 'AUTO'), binding_for(target, settings, 'AUTO')
    errors = []
    first, last = readback_frames(clip)
    for frame in range(first, last + 1, 3):
        scene.frame_set(frame)
        heads = [{j: np.array(o.matrix_world @ o.pose.bones[n].head) for j, n in m.mapping.items()}
                 for o, m in ((source, a), (target, b))]
        for j, c in CHAIN_BONES:
            errors.append(angle(heads[0][c] - heads[0][j], heads[1][c] - heads[1][j]))
    print(f"  retargeted Mixamo -> VRM: directions mean {np.mean(errors):.2f} deg, p95 {np.percentile(errors, 95):.2f}")
    assert np.mean(errors) < 3.0 and np.percentile(errors, 95) < 10.0
    settings.target = settings.retarget_source = None


def readback_frames(action):
    from moddm.readback import action_frames
    return action_frames(action)


def test_unmappable_rig_message():
    """A rig with no legs gets a message naming what is missing and how to fix it in the panel."""
    data = bpy.data.armatures.new("snake")
    obj = bpy.data.objects.new("snake", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    parent = None
    for i in range(6):
        bone = data.edit_bones.new(f"Segment{i}")
        bone.head, bone.tail = (0, -0.3 * i, 0.1), (0, -0.3 * (i + 1), 0.1)
        bone.parent = parent
        parent = bone
    bpy.ops.object.mode_set(mode='OBJECT')
    message = refusal(obj, "a rig without legs must be refused")
    assert "found no hips bone with two legs" in message and "missing: pelvis" in message
    assert "moddm panel" in message and "Rig preset" in message


if "--record" in sys.argv:  # test_same_motion_as_blender_3_4, in Blender 3.4.1
    np.savez(sys.argv[sys.argv.index("--record") + 1], **keyed_joints())
    sys.exit(0)

suite = Suite("test_retarget")
suite.run(test_unmappable_rig_message)
suite.run(test_shape_maps_known_rigs_too)
suite.run(test_presets_from_the_module)
suite.run(test_user_preset_validated)
suite.run(test_bone_map_override_saved_as_preset)
for test in (test_vrm_names, test_retarget_action, test_mixamo_scaled_rotated, test_unreal_centimetres, test_metarig_a_pose, test_cleanup_keeps_limbs,
             test_game_rig_mapped_by_shape, test_rigify_metarig, test_rigify_generated_rig, test_ue4_mannequin,
             test_rigify_deform_only, test_ik_feet_under_the_root, test_same_motion_as_blender_3_4):
    if test is test_same_motion_as_blender_3_4 and bpy.app.version[:2] == (3, 4):
        suite.does_not_apply(test, "this is the release the others are compared with")
    elif test is test_same_motion_as_blender_3_4 and not REFERENCE_BLENDER:
        suite.skip(test, "needs Debian's Blender 3.4.1 on PATH to compare with")
    elif have_generator():
        suite.run(test)
    else:
        suite.skip(test, f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
suite.finish()
