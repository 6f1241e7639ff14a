"""Foot-contact cleanup: while a foot is planted (HumanML3D contact channels), hold it where it landed and
re-solve the knee with two-bone IK so the leg keeps its bone lengths."""
import numpy as np

_THRESHOLD = 0.5
_RELEASE_FRAMES = 4  # frames over which a held foot eases back to its own path after lifting


def _leg(skeleton, side):
    names = skeleton.joint_names
    return tuple(names.index(f"{side}_{part}") for part in ("hip", "knee", "ankle", "foot"))


def _two_bone(hip, knee, ankle_target, upper, lower):
    """Knee position for a leg of given lengths reaching ankle_target, bending in the original knee's plane.
    Returns (knee, reachable ankle)."""
    to_target = ankle_target - hip
    distance = np.linalg.norm(to_target)
    reach = np.clip(distance, abs(upper - lower) + 1e-6, upper + lower - 1e-6)
    axis = to_target / max(distance, 1e-9)
    ankle = hip + axis * reach
    along = (upper * upper - lower * lower + reach * reach) / (2.0 * reach)
    height = np.sqrt(max(upper * upper - along * along, 0.0))
    bend = (knee - hip) - np.dot(knee - hip, axis) * axis
    norm = np.linalg.norm(bend)
    bend = bend / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])  # straight leg: bend forward (+Z)
    return hip + axis * along + bend * height, ankle


def pin_feet(joints, contacts, skeleton):
    """joints (T, 22, 3) reference axes (Y up); contacts (T, 4). A copy with planted feet held still
    horizontally (heel = ankle channel, toe = foot channel; the planted one is the pivot)."""
    joints = np.array(joints, dtype=np.float64)
    contacts = np.asarray(contacts) > _THRESHOLD
    frames = joints.shape[0]
    for side, (heel_channel, toe_channel) in (("left", (0, 1)), ("right", (2, 3))):
        hip, knee, ankle, toe = _leg(skeleton, side)
        offsets = np.zeros((frames, 3))
        anchor, pivot, released = None, None, _RELEASE_FRAMES
        for t in range(frames):
            planted = ankle if contacts[t, heel_channel] else toe if contacts[t, toe_channel] else None
            if planted is not None:
                if planted != pivot or anchor is None:
                    # Keep the offset already applied (pivot change, easing out) so the foot does not jump.
                    current = offsets[t - 1] if t > 0 else np.zeros(3)
                    anchor, pivot = joints[t, planted] + current, planted
                offsets[t] = anchor - joints[t, planted]
                offsets[t, 1] = 0.0  # hold horizontally; heights come from the motion
                released = 0
            else:
                anchor, pivot = None, None
                if released < _RELEASE_FRAMES and t > 0:
                    released += 1
                    offsets[t] = offsets[t - 1] * (1.0 - released / _RELEASE_FRAMES)
        moved = np.flatnonzero(np.any(offsets != 0.0, axis=1))
        for t in moved:
            upper = np.linalg.norm(joints[t, knee] - joints[t, hip])
            lower = np.linalg.norm(joints[t, ankle] - joints[t, knee])
            foot = joints[t, toe] - joints[t, ankle]
            new_knee, new_ankle = _two_bone(joints[t, hip], joints[t, knee], joints[t, ankle] + offsets[t],
                                            upper, lower)
            joints[t, knee], joints[t, ankle], joints[t, toe] = new_knee, new_ankle, new_ankle + foot
    return joints
