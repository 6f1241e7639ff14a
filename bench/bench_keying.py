"""Time to key a 196-frame motion onto the 22-bone reference armature (solve + F-curve writes), against a
per-frame keyframe_insert baseline writing the same channels.
Run: blender -b --factory-startup -P bench/bench_keying.py"""
import os
import sys

import bpy
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "addon"))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from timing import best_of  # noqa: E402
from moddm import keying, native  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

FRAMES = 196
fixture = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "..", "shared", "fixtures",
                       "humanml3d", "012314_new_joint_vecs.npy")
joints = native.features_to_joints(np.load(fixture))
joints = keying.resample(joints, len(joints) - 1, FRAMES - 1)  # stretch the clip to 196 frames
obj = create_reference_armature(bpy.context, mannequin=False)
binding = RigBinding(obj, 'REFERENCE')
scene = bpy.context.scene


native_s = best_of(5, lambda: native.require("solve_pose")(joints, binding.rest))
solve_s = best_of(5, lambda: keying.solve(binding, joints))
key_s = best_of(5, lambda: keying.key_joints(scene, binding, joints, "bench", native.Skeleton().fps))
rotations, locations = keying.solve(binding, joints)


def baseline():
    obj.animation_data.action = bpy.data.actions.new("baseline")
    bones = obj.pose.bones
    for t in range(FRAMES):
        for j, q in rotations.items():
            bone = bones[binding.mapping[j]]
            bone.rotation_quaternion = q[t]
            bone.keyframe_insert("rotation_quaternion", frame=t + 1, group=bone.name)
        for j, v in locations.items():
            bone = bones[binding.mapping[j]]
            bone.location = v[t]
            bone.keyframe_insert("location", frame=t + 1, group=bone.name)


baseline_s = best_of(1, baseline)
curves = 4 * len(rotations) + 3 * len(locations)
print(f"bench_keying: {FRAMES} frames, {len(rotations)} bones, {curves} F-curves")
print(f"  native swing-twist solve:                {native_s * 1000:8.1f} ms")
print(f"  + conversion to bone space:              {(solve_s - native_s) * 1000:8.1f} ms")
print(f"  + writing the action (foreach_set):      {(key_s - solve_s) * 1000:8.1f} ms")
print(f"  = keying total:                          {key_s * 1000:8.1f} ms   (target < 100 ms)")
print(f"  keyframe_insert per frame (baseline):    {baseline_s * 1000:8.1f} ms")
print(f"  speed-up over keyframe_insert: {baseline_s / key_s:.1f}x (writes alone: {baseline_s / (key_s - solve_s):.0f}x)")
