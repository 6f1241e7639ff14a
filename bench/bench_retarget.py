"""Time to retarget a 196-frame motion onto a 65-bone Mixamo-style rig (0.01 scale, 90 degree X rotation, fingers
and twist bones): binding the rig, the native rig-pose stage with the foot cleanup (feet held, floor settling), and
writing the F-curves.
Target: under 200 ms. Run: blender -b --factory-startup -P bench/bench_retarget.py"""
import os
import sys

import bpy
import numpy as np
from mathutils import Vector

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "addon"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from timing import best_of  # noqa: E402
from moddm import keying, native  # noqa: E402
from moddm.armature import rest_heads  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

FRAMES = 196
fixture = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "..", "shared", "fixtures",
                       "humanml3d", "012314_new_joint_vecs.npy")
features = np.load(fixture)
skeleton = native.Skeleton()
joints = native.features_to_joints(features)
contact = features[:, native.feature_slice("foot_contact")].astype(np.float64)
joints = keying.resample(joints, len(joints) - 1, FRAMES - 1)  # stretch the clip to 196 frames
contact = keying.resample(contact[:, :, None], len(contact) - 1, FRAMES - 1)[:, :, 0]

NAMES = {"pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
         "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine1", "left_ankle": "LeftFoot",
         "right_ankle": "RightFoot", "spine3": "Spine2", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
         "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
         "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
         "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand"}


def rig():
    """22 mapped bones, 30 finger bones, 8 twist bones, toe and head ends, eyes: 65 bones."""
    data = bpy.data.armatures.new("bench")
    obj = bpy.data.objects.new("bench", data)
    bpy.context.scene.collection.objects.link(obj)
    obj.scale = (0.01,) * 3
    obj.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    rest = rest_heads(skeleton) * 100.0  # centimetres
    rest = np.stack([rest[:, 0], rest[:, 2], -rest[:, 1]], axis=1)  # Z-up world -> Y-up armature data
    bones = {}
    for j, joint in enumerate(skeleton.joint_names):
        bone = data.edit_bones.new("mixamorig:" + NAMES[joint])
        bone.head = Vector(rest[j])
        child = skeleton.primary_child(j)
        bone.tail = Vector(rest[child]) if child is not None else Vector(rest[j] + (0, 8, 4))
        bones[j] = bone
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            bones[j].parent = bones[p]

    def extra(name, parent, offset):
        bone = data.edit_bones.new("mixamorig:" + name)
        bone.head = parent.tail
        bone.tail = parent.tail + Vector(offset)
        bone.parent = parent
        return bone
    for side, j, sign in (("Left", skeleton.joint_names.index("left_wrist"), 1),
                          ("Right", skeleton.joint_names.index("right_wrist"), -1)):
        for finger in ("Thumb", "Index", "Middle", "Ring", "Pinky"):
            parent = bones[j]
            for k in range(1, 4):
                parent = extra(f"{side}Hand{finger}{k}", parent, (sign * 2.5, 0, 0))
        for part in ("UpLeg", "Leg", "Arm", "ForeArm"):
            base = [b for b in bones.values() if b.name == f"mixamorig:{side}{part}"][0]
            twist = data.edit_bones.new(f"mixamorig:{side}{part}Twist")
            twist.head, twist.tail, twist.parent = base.head, base.head + (base.tail - base.head) * 0.5, base
        extra(f"{side}ToeEnd", bones[skeleton.joint_names.index(f"{side.lower()}_foot")], (0, 0, 4))
        extra(f"{side}Eye", bones[skeleton.joint_names.index("head")], (sign * 3, 2, 8))
    extra("HeadTop_End", bones[skeleton.joint_names.index("head")], (0, 10, 0))
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj


obj = rig()
scene = bpy.context.scene
bind_s = best_of(5, lambda: RigBinding(obj, 'AUTO'))
binding = RigBinding(obj, 'AUTO')
solve_s = best_of(5, lambda: keying.solve(binding, joints, contact, True, True))
key_s = best_of(5, lambda: keying.key_joints(scene, binding, joints, "bench", skeleton.fps, contacts=contact,
                                             feet_on_floor=True, pin_feet=True))
total = bind_s + key_s
print(f"retarget {FRAMES} frames onto a {len(obj.data.bones)}-bone rig ({len(binding.mapping)} mapped, preset "
      f"{binding.preset}): bind {bind_s * 1000:.1f} ms, rig-pose stage with the foot cleanup {solve_s * 1000:.1f} ms, "
      f"solve + F-curves {key_s * 1000:.1f} ms, total {total * 1000:.1f} ms (target < 200 ms)")
sys.exit(0 if total < 0.2 else 1)
