"""Joint positions -> native swing-twist solve -> pose-bone keys, written as whole F-curves at once."""
import bpy
import numpy as np

from .native import H3D_TO_BLENDER, ModdmError, require

_LINEAR = 1  # index of 'LINEAR' in the keyframe interpolation enum (CONSTANT, LINEAR, BEZIER, ...)
# 4.4 introduced slotted (layered) actions; 5.0 removed action.fcurves.
SLOTTED_ACTIONS = bpy.app.version >= (4, 4, 0)


def qmul(a, b):
    """Hamilton product of (..., 4) wxyz quaternion arrays."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def qconj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def continuous(quaternions):
    """Flip signs so consecutive keys take the short way (q and -q are the same rotation)."""
    q = quaternions.copy()
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q


def resample(joints, source_fps, target_fps):
    """Linear resampling of (T, J, 3) positions from source_fps to target_fps (the last frame may be dropped
    when the duration is not a whole number of target frames)."""
    if source_fps == target_fps:
        return joints
    frames = joints.shape[0]
    count = int(np.floor((frames - 1) * target_fps / source_fps + 1e-9)) + 1
    t = np.arange(count) * (source_fps / target_fps)
    i = np.minimum(np.floor(t).astype(int), frames - 2)
    w = (t - i)[:, None, None]
    return joints[i] * (1.0 - w) + joints[i + 1] * w


def qrot(q, v):
    w, u = q[..., :1], q[..., 1:]
    return v + 2.0 * (w * np.cross(u, v) + np.cross(u, np.cross(u, v)))


def foot_heights(binding, carried, pelvis):
    """{side: (T,) world z of the lowest point of that foot} for a pose whose pelvis head is at `pelvis` (T, 3,
    armature space): forward kinematics on the rig's own rest offsets."""
    to_arm = binding.to_armature
    world3 = binding.world[:3, :3]

    def turn(j, vectors):  # a rest offset (armature space) turned by bone j's pose
        return qrot(carried[j], vectors @ to_arm) @ to_arm.T

    heads = {0: pelvis}

    def head(j):
        if j not in heads:
            a = binding.ancestor[j]
            heads[j] = head(a) + turn(a, binding.rest_head[j] - binding.rest_head[a])
        return heads[j]
    out = {}
    for side, points in binding.feet.items():
        z = [(head(d) + turn(d, p - binding.rest_head[d])) @ world3[2] + binding.world[2, 3] for d, p in points]
        out[side] = np.min(z, axis=0)
    return out


def floor_offset(binding, carried, pelvis, contacts=None):
    """World-z offset that puts the planted feet (contacts (T, 4) L_ankle, L_foot, R_ankle, R_foot; without them
    the lower foot of each frame) on the rig's floor: the median over the planted frames."""
    heights = foot_heights(binding, carried, pelvis)
    if not heights:
        return 0.0
    both = np.stack([heights.get(side, np.full(len(pelvis), np.inf)) for side in ("left", "right")], axis=1)
    lowest = both.min(axis=1)
    if contacts is not None:
        planted = np.asarray(contacts)[:, [[0, 1], [2, 3]]].max(axis=2) > 0.5
        planted_low = np.where(planted, both, np.inf).min(axis=1)
        if np.isfinite(planted_low).sum() >= max(3, len(pelvis) // 10):
            lowest = planted_low[np.isfinite(planted_low)]
    return binding.floor - float(np.median(lowest))


# The most the foot cleanup moves the pelvis up or down (m on the reference skeleton, scaled to the rig).
SETTLE_LIMIT = 0.04


def settle(binding, carried, pelvis, contacts):
    """Per-frame world-z offsets of the pelvis that put each planted foot's lowest point on the rig's floor
    (within SETTLE_LIMIT), interpolated between planted frames so the body eases in and out of the contacts."""
    heights = foot_heights(binding, carried, pelvis)
    frames = len(pelvis)
    if not heights or contacts is None:
        return np.zeros(frames)
    planted = np.asarray(contacts)[:, [[0, 1], [2, 3]]].max(axis=2) > 0.5
    both = np.stack([heights.get(side, np.full(frames, np.inf)) for side in ("left", "right")], axis=1)
    lowest = np.where(planted, both, np.inf).min(axis=1)
    known = np.isfinite(lowest)
    if not known.any():
        return np.zeros(frames)
    limit = SETTLE_LIMIT * binding.scale
    error = np.clip(binding.floor - lowest[known], -limit, limit)
    return np.interp(np.arange(frames), np.flatnonzero(known), error)


def solve(binding, joints, contacts=None, feet_on_floor=False):
    """Blender pose-bone quaternions (T, 4) per mapped joint and locations (T, 3) per located joint. A rig other
    than the reference armature stands where it was at rest, its planted feet (contacts, else the lower foot) on
    its own floor (the lowest point of its feet at rest); feet_on_floor: frame by frame (the foot cleanup's
    pelvis height), not only on average."""
    joints = np.ascontiguousarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (binding.skeleton.count, 3) or joints.shape[0] < 1:
        raise ModdmError(f"joint positions must have shape (frames, {binding.skeleton.count}, 3), got {joints.shape}")
    if not np.all(np.isfinite(joints)):
        raise ModdmError("joint positions contain NaN or infinity")
    solve_pose = require("solve_pose")
    try:
        _, local = solve_pose(joints, binding.rest)
    except (RuntimeError, ValueError) as error:
        raise ModdmError(f"pose solve failed: {error}") from None
    local = np.asarray(local, dtype=np.float64)
    world = np.empty_like(local)
    for j, p in enumerate(binding.skeleton.parents):
        world[:, j] = local[:, j] if p < 0 else qmul(world[:, p], local[:, j])
    carried = {j: world[:, binding.carried[j]] for j in binding.mapping}
    rotations = {}
    for j, m in binding.conjugation.items():
        a = binding.ancestor[j]
        relative = carried[j] if a is None else qmul(qconj(carried[a]), carried[j])
        rotations[j] = continuous(qmul(qmul(qconj(m)[None], relative), m[None]))
    # Targets in armature space (root motion scaled to the rig). A free bone's location is its head's
    # offset from the mapped ancestor, undone by the ancestor's rotation, minus the rest offset, in its
    # own rest frame: loc = R^T (G_a^T (h - h_a) - (r - r_a)).
    world_targets = (joints * binding.scale) @ H3D_TO_BLENDER.T
    to_armature = binding.world_inverse
    targets = world_targets @ to_armature[:3, :3].T + to_armature[:3, 3]
    binding.offset = np.zeros(3)  # world offset of the keyed motion from the scaled joints (kept on the action)
    if not binding.exact:
        binding.offset[:2] = binding.rest_pelvis_world[:2]
        targets = (world_targets + binding.offset) @ to_armature[:3, :3].T + to_armature[:3, 3]
        binding.offset[2] = floor_offset(binding, carried, targets[:, 0], contacts)
        world_targets = world_targets + binding.offset
        targets = world_targets @ to_armature[:3, :3].T + to_armature[:3, 3]
        if feet_on_floor:
            world_targets[..., 2] += settle(binding, carried, targets[:, 0], contacts)[:, None]
            targets = world_targets @ to_armature[:3, :3].T + to_armature[:3, 3]
    locations = {}
    for j in binding.located:
        a = binding.ancestor[j]
        if a is None:
            offset, rest_offset = targets[:, j], binding.rest_head[j]
        else:
            undone = qrot(qconj(carried[a]), (targets[:, j] - targets[:, a]) @ binding.to_armature)
            offset, rest_offset = undone @ binding.to_armature.T, binding.rest_head[j] - binding.rest_head[a]
        locations[j] = (offset - rest_offset) @ binding.rest_rotation[j]
    return rotations, locations


def new_action(obj, name):
    """A new action assigned to obj; the action it had is kept (fake user) rather than overwritten.
    Returns (action, fcurve factory (data_path, index, group) -> FCurve)."""
    data = obj.animation_data or obj.animation_data_create()
    if data.action is not None:
        data.action.use_fake_user = True
    action = bpy.data.actions.new(name)
    action.use_fake_user = True
    if SLOTTED_ACTIONS:
        slot = action.slots.new(id_type='OBJECT', name=obj.name)
        strip = action.layers.new("Layer").strips.new(type='KEYFRAME')
        channelbag = strip.channelbag(slot, ensure=True)
        groups = {}

        def new_fcurve(path, index, group):
            curve = channelbag.fcurves.new(path, index=index)
            if group not in groups:
                groups[group] = channelbag.groups.new(group)
            curve.group = groups[group]
            return curve
        data.action = action
        data.action_slot = slot
    else:
        action.id_root = 'OBJECT'

        def new_fcurve(path, index, group):
            return action.fcurves.new(path, index=index, action_group=group)
        data.action = action
    return action, new_fcurve


def write_curve(curve, frames, values):
    count = len(frames)
    curve.keyframe_points.add(count)
    co = np.empty(2 * count, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    curve.keyframe_points.foreach_set('co', co)
    curve.keyframe_points.foreach_set('interpolation', np.full(count, _LINEAR, dtype=np.int32))
    curve.update()


def write_pose(obj, name, frames, rotations, locations):
    """One new action keying rotation_quaternion ({bone name: (T, 4)}) and location ({bone name: (T, 3)})
    on the given frames."""
    action, new_fcurve = new_action(obj, name)
    for bone_name, quaternions in rotations.items():
        obj.pose.bones[bone_name].rotation_mode = 'QUATERNION'
        path = f'pose.bones["{bone_name}"].rotation_quaternion'
        for i in range(4):
            write_curve(new_fcurve(path, i, bone_name), frames, quaternions[:, i])
    for bone_name, values in locations.items():
        path = f'pose.bones["{bone_name}"].location'
        for i in range(3):
            write_curve(new_fcurve(path, i, bone_name), frames, values[:, i])
    return action


def key_joints(scene, binding, joints, name, source_fps, frame_start=1, match_scene_fps=True, contacts=None,
               feet_on_floor=False):
    """Key (T, 22, 3) reference-axis joint positions onto the bound armature as a new action.
    match_scene_fps: set the scene to the motion's rate (one key per motion frame); otherwise resample
    the motion to the scene's rate. Sets the scene frame range to the motion. contacts: (T, 4) foot-contact
    channels of the motion, which say where the feet stand on the rig's floor (feet_on_floor: frame by frame)."""
    if match_scene_fps:
        scene.render.fps, scene.render.fps_base = int(source_fps), 1.0
    else:
        scene_fps = scene.render.fps / scene.render.fps_base
        if contacts is not None:
            contacts = resample(np.asarray(contacts, dtype=np.float64)[:, :, None], source_fps, scene_fps)[:, :, 0]
        joints = resample(joints, source_fps, scene_fps)
    rotations, locations = solve(binding, joints, contacts, feet_on_floor)
    frames = frame_start + np.arange(joints.shape[0], dtype=np.float64)
    action = write_pose(binding.object, name, frames, {binding.mapping[j]: q for j, q in rotations.items()},
                        {binding.mapping[j]: v for j, v in locations.items()})
    action["moddm_offset"] = [float(v) for v in binding.offset]
    scene.frame_start, scene.frame_end = frame_start, frame_start + joints.shape[0] - 1
    return action
