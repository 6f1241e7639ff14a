"""The reference armature (22 bones in the native skeleton's rest pose) and a skinned mannequin mesh."""
import bpy
import numpy as np
from mathutils import Vector

from .native import Skeleton, to_blender

# Length of the bones that end the chains (head, hands, toes), as a fraction of their parent bone.
_LEAF_FRACTION = 0.5
# Mannequin radius (m) of each bone's capsule, by joint name; bones not listed use _DEFAULT_RADIUS.
_RADII = {"pelvis": 0.11, "spine1": 0.12, "spine2": 0.13, "spine3": 0.14, "neck": 0.05, "head": 0.1,
          "left_hip": 0.075, "right_hip": 0.075, "left_knee": 0.055, "right_knee": 0.055,
          "left_ankle": 0.045, "right_ankle": 0.045, "left_foot": 0.035, "right_foot": 0.035,
          "left_collar": 0.05, "right_collar": 0.05, "left_wrist": 0.035, "right_wrist": 0.035}
_DEFAULT_RADIUS = 0.045


def rest_heads(skeleton):
    """Bone heads in Blender axes, lifted so the lowest joint stands on the floor (z = 0)."""
    heads = to_blender(skeleton.rest_positions)
    heads[:, 2] -= heads[:, 2].min()
    return heads


def _tails(skeleton, heads):
    tails = np.zeros_like(heads)
    for j in range(skeleton.count):
        child = skeleton.primary_child(j)
        if child is not None:
            tails[j] = heads[child]
        else:
            parent = skeleton.parents[j]
            direction = heads[j] - heads[parent]
            if skeleton.joint_names[j] == "head":
                direction = np.array([0.0, 0.0, 0.2])  # the head joint sits at the neck's top; point up
            tails[j] = heads[j] + direction * _LEAF_FRACTION
    return tails


def _link_object(context, obj):
    collection = context.collection or context.scene.collection
    collection.objects.link(obj)


def create_reference_armature(context, name="moddm_character", mannequin=True):
    """An armature with one bone per skeleton joint (named after it, head at the joint), optionally skinned."""
    skeleton = Skeleton()
    heads = rest_heads(skeleton)
    tails = _tails(skeleton, heads)

    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    _link_object(context, obj)
    previous_active = context.view_layer.objects.active
    for other in context.view_layer.objects.selected:
        other.select_set(False)
    context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode='EDIT')
    bones = []
    for j, joint in enumerate(skeleton.joint_names):
        bone = data.edit_bones.new(joint)
        bone.head = Vector(heads[j])
        bone.tail = Vector(tails[j])
        direction = (tails[j] - heads[j]) / np.linalg.norm(tails[j] - heads[j])
        # Z axis forward (-Y) for limbs and spine; up for bones that themselves point forward (feet).
        bone.align_roll(Vector((0.0, 0.0, 1.0)) if abs(direction[1]) > 0.7 else Vector((0.0, -1.0, 0.0)))
        bones.append(bone)
    for j, parent in enumerate(skeleton.parents):
        if parent >= 0:
            # Unconnected, so each head can be keyed to its joint exactly (generated motion's bone lengths vary).
            bones[j].parent = bones[parent]
            bones[j].use_connect = False
    bpy.ops.object.mode_set(mode='OBJECT')
    for pose_bone in obj.pose.bones:
        pose_bone.rotation_mode = 'QUATERNION'
    obj.show_in_front = True
    if mannequin:
        create_mannequin(context, obj, skeleton, heads, tails)
    if previous_active is None:
        context.view_layer.objects.active = obj
    return obj


def _capsule(head, tail, radius, rings=8, segments=12):
    """Vertices and quad faces of an elongated sphere from head to tail (overlapping its neighbours)."""
    axis = tail - head
    length = np.linalg.norm(axis)
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    half = length * 0.5 + radius * 0.5
    centre = (head + tail) * 0.5
    ring_points = []
    for t in theta:
        for p in phi:
            ring_points.append(centre + z * (-np.cos(t) * half) + radius * np.sin(t) * (np.cos(p) * x + np.sin(p) * y))
    verts = [centre - z * half] + ring_points + [centre + z * half]
    faces = []
    last = len(verts) - 1
    for s in range(segments):
        faces.append((0, 1 + (s + 1) % segments, 1 + s))
    for r in range(len(theta) - 1):
        for s in range(segments):
            a = 1 + r * segments + s
            b = 1 + r * segments + (s + 1) % segments
            faces.append((a, b, b + segments, a + segments))
    base = 1 + (len(theta) - 1) * segments
    for s in range(segments):
        faces.append((base + s, base + (s + 1) % segments, last))
    return verts, faces


def create_mannequin(context, armature, skeleton, heads, tails):
    """One mesh of capsules, each weighted fully to its bone, deformed by an Armature modifier."""
    verts, faces, groups = [], [], []
    for j, joint in enumerate(skeleton.joint_names):
        head, tail = heads[j], tails[j]
        radius = _RADII.get(joint, _DEFAULT_RADIUS)
        if joint == "pelvis":  # a wide hip block spanning both hip joints
            hips = [k for k in skeleton.children(j) if skeleton.joint_names[k].endswith("hip")]
            head, tail = heads[hips[0]] + (0, 0, 0.03), heads[hips[1]] + (0, 0, 0.03)
            radius = 0.1
        if joint == "head":
            radius = 0.11
        v, f = _capsule(np.asarray(head), np.asarray(tail), radius)
        offset = len(verts)
        verts.extend(v)
        faces.extend(tuple(i + offset for i in face) for face in f)
        groups.append((joint, range(offset, offset + len(v))))
    mesh = bpy.data.meshes.new(armature.name + "_mannequin")
    mesh.from_pydata([tuple(v) for v in verts], [], faces)
    mesh.update()
    for polygon in mesh.polygons:
        polygon.use_smooth = True
    obj = bpy.data.objects.new(armature.name + "_mannequin", mesh)
    _link_object(context, obj)
    for joint, indices in groups:
        obj.vertex_groups.new(name=joint).add(list(indices), 1.0, 'REPLACE')
    obj.parent = armature
    modifier = obj.modifiers.new("Armature", 'ARMATURE')
    modifier.object = armature
    return obj
