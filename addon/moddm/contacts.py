"""Foot-contact cleanup: while a foot is planted (HumanML3D contact channels), hold it where it landed (within
MAX_HOLD of the motion's own foot) and re-solve the knee with two-bone IK so the leg keeps its bone lengths; the
keying then moves the pelvis up or down (keying.SETTLE_LIMIT at most) so planted feet touch the rig's floor."""
import numpy as np

_THRESHOLD = 0.5
_RELEASE_FRAMES = 4  # frames over which a held foot eases back to its own path after lifting
# The most a held foot may stray from the motion's own foot (m): beyond it the hold gives and the foot slides with
# the motion, so a sliding generated foot never drags the knee and hip far from the motion.
MAX_HOLD = 0.06
# The most a flat foot's direction may stray from the motion's (the held toe's offset over the foot's length).
MAX_TURN = 0.1


def _leg(skeleton, side):
    names = skeleton.joint_names
    return tuple(names.index(f"{side}_{part}") for part in ("hip", "knee", "ankle", "foot"))


def _two_bone(hip, knee, ankle_target, upper, lower):
    """Knee position for a leg of given lengths reaching ankle_target (Y up), bending in the original knee's
    plane. Returns (knee, reached ankle)."""
    longest = upper + lower - 1e-6
    to_target = ankle_target - hip
    across = np.linalg.norm(to_target[[0, 2]])
    if np.linalg.norm(to_target) > longest and across < longest:
        # Out of reach: lift the ankle (a few millimetres) rather than let it slide.
        to_target[1] = -np.sqrt(longest * longest - across * across)
    distance = np.linalg.norm(to_target)
    reach = np.clip(distance, abs(upper - lower) + 1e-6, longest)
    axis = to_target / max(distance, 1e-9)
    ankle = hip + axis * reach
    along = (upper * upper - lower * lower + reach * reach) / (2.0 * reach)
    height = np.sqrt(max(upper * upper - along * along, 0.0))
    bend = (knee - hip) - np.dot(knee - hip, axis) * axis
    norm = np.linalg.norm(bend)
    bend = bend / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])  # straight leg: bend forward (+Z)
    return hip + axis * along + bend * height, ankle


def _pivot_position(raw, turns, t, joint, ankle):
    return raw[t, ankle] if joint == ankle else raw[t, joint] + turns[t]


def _ease(previous, released):
    return previous * (1.0 - released / _RELEASE_FRAMES)


def pin_feet(joints, contacts, skeleton):
    """joints (T, 22, 3) reference axes (Y up); contacts (T, 4). A copy in which a planted foot does not slide:
    the heel (ankle channel) or else the toe (foot channel) is held horizontally where it landed, and while
    both are down the foot keeps its orientation. Heights come from the motion; knees follow by IK."""
    raw = np.asarray(joints, dtype=np.float64)
    joints = raw.copy()
    contacts = np.asarray(contacts) > _THRESHOLD
    frames = joints.shape[0]
    for side, (heel_channel, toe_channel) in (("left", (0, 1)), ("right", (2, 3))):
        hip, knee, ankle, toe = _leg(skeleton, side)
        offsets = np.zeros((frames, 3))  # added to the ankle (and so the toe)
        turns = np.zeros((frames, 3))    # added to the ankle -> toe vector
        pivot, anchor, flat = None, None, None
        released = turned = _RELEASE_FRAMES
        for t in range(frames):
            heel, toe_down = contacts[t, heel_channel], contacts[t, toe_channel]
            foot = raw[t, toe] - raw[t, ankle]
            if heel and toe_down:
                if flat is None:
                    flat = foot + (turns[t - 1] if t > 0 else 0.0)
                turns[t], turned = flat - foot, 0
                stray = np.linalg.norm(turns[t]) / max(np.linalg.norm(foot), 1e-9)
                if stray > MAX_TURN:  # the foot turns with the motion beyond MAX_TURN
                    turns[t] *= MAX_TURN / stray
                    flat = foot + turns[t]
            else:
                flat = None
                if turned < _RELEASE_FRAMES and t > 0:
                    turned += 1
                    turns[t] = _ease(turns[t - 1], turned)
            planted = ankle if heel else toe if toe_down else None
            if planted is not None:
                position = _pivot_position(raw, turns, t, planted, ankle)
                if planted != pivot:
                    previous = offsets[t - 1] if t > 0 else np.zeros(3)
                    new_was_down = t > 0 and contacts[t - 1, heel_channel if planted == ankle else toe_channel]
                    if new_was_down:  # heel lifts, the toe was down too: the toe stays where it was
                        anchor = _pivot_position(raw, turns, t - 1, planted, ankle) + previous
                    elif pivot is not None:  # heel lands while the toe is down: the toe stays put
                        anchor = position + previous + _pivot_position(raw, turns, t - 1, pivot, ankle) \
                            - _pivot_position(raw, turns, t, pivot, ankle)
                    else:  # a fresh landing starts from the offset still easing out: no jump
                        anchor = position + previous
                    pivot = planted
                offsets[t] = anchor - position
                offsets[t, 1] = 0.0
                stray = np.linalg.norm(offsets[t])
                if stray > MAX_HOLD:  # the hold gives: the anchor follows the motion at the limit
                    offsets[t] *= MAX_HOLD / stray
                    anchor = position + offsets[t]
                released = 0
            else:
                pivot = None
                if released < _RELEASE_FRAMES and t > 0:
                    released += 1
                    offsets[t] = _ease(offsets[t - 1], released)
        for t in np.flatnonzero(np.any(offsets != 0.0, axis=1) | np.any(turns != 0.0, axis=1)):
            upper = np.linalg.norm(raw[t, knee] - raw[t, hip])
            lower = np.linalg.norm(raw[t, ankle] - raw[t, knee])
            foot = raw[t, toe] - raw[t, ankle]
            turned_foot = foot + turns[t]
            new_knee, new_ankle = _two_bone(raw[t, hip], raw[t, knee], raw[t, ankle] + offsets[t], upper, lower)
            joints[t, knee], joints[t, ankle] = new_knee, new_ankle
            joints[t, toe] = new_ankle + turned_foot * (np.linalg.norm(foot) / np.linalg.norm(turned_foot))
    return joints
