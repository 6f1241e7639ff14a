"""Which bone of an armature plays each skeleton joint, and the constant maths that turns the native solver's
parent-relative rotations (reference axes, rest = identity) into that armature's pose-bone rotations."""
import json
import os

import numpy as np
from mathutils import Matrix

from .native import H3D_TO_BLENDER, ModdmError, Skeleton

PRESETS = (
    ('AUTO', "Auto (by name)", "Pick the preset whose bone names match the most joints"),
    ('REFERENCE', "moddm reference", "Bones named after the skeleton's joints (the reference armature)"),
    ('MIXAMO', "Mixamo", "mixamorig:Hips, LeftUpLeg, ... (any 'prefix:')"),
    ('RIGIFY', "Rigify", "DEF- bones, else ORG- bones, else metarig names"),
    ('UNREAL', "Unreal", "pelvis, thigh_l, calf_l, ..."),
    ('SHAPE', "By shape", "Map the bones by the rig's shape: the hips bone with the two legs and the spine as children, "
              "legs as chains ending in feet, the spine up to the head, the arms by their side"),
)
# AUTO takes the best name preset when it maps the pelvis and at least this many joints, else the rig's shape.
_NAMES_ENOUGH = 16


def _load_presets():
    with open(os.path.join(os.path.dirname(__file__), "presets", "rigs.json"), encoding="utf-8") as f:
        presets = json.load(f)
    presets.pop("_about", None)
    return presets


def _plain(name):
    return name.rsplit(":", 1)[-1].lower()


def _match(candidates, bone_names):
    by_plain = {_plain(b): b for b in bone_names}
    for candidate in [candidates] if isinstance(candidates, str) else candidates:
        if candidate in bone_names:
            return candidate
        if _plain(candidate) in by_plain:
            return by_plain[_plain(candidate)]
    return None


class _Shape:
    """A rig's bones as a tree with rest heads and tails in world space (Z up, the character facing -Y, its left
    at +X)."""

    def __init__(self, bones, world):
        self.bones = {b.name: b for b in bones}
        self.head = {b.name: (world @ np.append(np.array(b.head_local), 1.0))[:3] for b in bones}
        self.tail = {b.name: (world @ np.append(np.array(b.tail_local), 1.0))[:3] for b in bones}
        self.size = max(1e-9, max(p[2] for p in self.tail.values()) - min(p[2] for p in self.head.values()))

    def children(self, name):
        return [c.name for c in self.bones[name].children]

    def chain(self, name, score):
        """name and the bones after it, each the child that scores highest."""
        out = [name]
        while self.children(out[-1]):
            out.append(max(self.children(out[-1]), key=score))
        return out

    def length(self, name):
        return float(np.linalg.norm(self.tail[name] - self.head[name]))

    def leg(self, name):
        """A chain from `name` of at least three bones going down (thigh, shin, foot), else None."""
        chain = self.chain(name, lambda c: -self.head[c][2])[:3]
        toes = self.children(chain[-1]) if len(chain) == 3 else []
        if toes:  # the toe: the foot's child reaching furthest forward (-Y), not a heel bone
            chain.append(min(toes, key=lambda c: self.tail[c][1]))
        if len(chain) < 3:
            return None
        drops = [self.head[a][2] - self.head[b][2] for a, b in zip(chain, chain[1:3])]
        return chain if min(drops) > 0.1 * self.size else None

    def hips(self):
        """(hips bone, [two leg chains], spine child) of the first bone, top down, with two legs and a child going up."""
        order = sorted(self.bones, key=lambda n: len(self.bones[n].parent_recursive))
        for name in order:
            legs = [leg for leg in (self.leg(c) for c in self.children(name)) if leg]
            ups = [c for c in self.children(name) if self.head[c][2] >= self.head[name][2] - 1e-6 * self.size
                   and not any(c == leg[0] for leg in legs) and self.children(c)]
            if len(legs) >= 2 and ups:
                legs = sorted(legs, key=lambda leg: self.head[leg[1]][2])[:2]
                return name, legs, max(ups, key=lambda c: self.subtree_top(c))
        return None

    def subtree_top(self, name):
        return max([self.tail[name][2]] + [self.subtree_top(c) for c in self.children(name)])

    def arm(self, name, chest):
        """collar (or None), upper arm, forearm, hand of the side chain starting at `name`, else None."""
        side = np.sign(self.tail[name][0] - self.head[chest][0])
        chain = self.chain(name, lambda c: side * self.tail[c][0])
        # The hand: the first bone with several children (fingers), else the chain's last real bone.
        hand = next((i for i, b in enumerate(chain) if len(self.children(b)) >= 3), len(chain) - 1)
        if hand < 2:
            return None
        return ([chain[hand - 3]] if hand >= 3 else [None]) + chain[hand - 2:hand + 1]


def map_by_shape(bones, world, skeleton):
    """joint index -> bone name from the rig's shape, and a sentence on what could not be found ("" if none)."""
    shape = _Shape(list(bones), world)
    names = {n: j for j, n in enumerate(skeleton.joint_names)}
    found = shape.hips() if shape.bones else None
    if found is None:
        return {}, ("found no hips bone with two legs (chains of three bones going down: thigh, shin, foot) and the "
                    "spine as children")
    hips, legs, spine_root = found
    mapping = {0: hips}
    for leg in legs:
        side = "left" if shape.head[leg[1]][0] > shape.head[hips][0] else "right"
        for part, bone in zip(("hip", "knee", "ankle", "foot"), leg):
            mapping[names[f"{side}_{part}"]] = bone
    # The spine goes up to the chest, the first bone with arms (side chains) and a child going up.
    spine, problems = [], []
    chest, arms, up = None, [], None
    for bone in shape.chain(spine_root, lambda c: shape.subtree_top(c)):
        spine.append(bone)
        sides = [c for c in shape.children(bone) if shape.arm(c, bone) is not None
                 and abs(shape.tail[c][0] - shape.head[bone][0]) > 0.03 * shape.size]
        ups = [c for c in shape.children(bone) if c not in sides]
        if len(sides) >= 2 and ups:
            chest, arms, up = bone, sides, max(ups, key=lambda c: shape.subtree_top(c))
            break
    if chest is None:
        return mapping, "found no chest bone (a spine bone with both arms and the neck as children)"
    mapping[names["spine3"]] = chest
    if len(spine) >= 2:
        mapping[names["spine1"]] = spine[0]
    if len(spine) >= 3:
        mapping[names["spine2"]] = spine[len(spine) // 2 if len(spine) > 3 else 1]
    neck_chain = shape.chain(up, lambda c: shape.subtree_top(c))
    mapping[names["neck"]] = neck_chain[0]
    if len(neck_chain) >= 2:
        mapping[names["head"]] = max(neck_chain[1:], key=shape.length)
    for arm in arms:
        collar, upper, fore, hand = shape.arm(arm, chest)
        side = "left" if shape.head[hand][0] > shape.head[chest][0] else "right"
        for part, bone in zip(("collar", "shoulder", "elbow", "wrist"), (collar, upper, fore, hand)):
            if bone is not None and names[f"{side}_{part}"] not in mapping:
                mapping[names[f"{side}_{part}"]] = bone
    return mapping, ""


def find_mapping(bone_names, preset, skeleton, bones=None, world=None):
    """(mapping joint index -> bone name, preset used, names of unmapped joints). bones / world: the armature's
    bones and world matrix, which AUTO and SHAPE map by the rig's shape when no name preset fits."""
    presets = _load_presets()
    presets["REFERENCE"] = {name: name for name in skeleton.joint_names}
    if preset == 'SHAPE' or (preset == 'AUTO' and bones is not None):
        if preset == 'AUTO':
            mapping, used, unmapped = find_mapping(bone_names, 'AUTO', skeleton)
            if 0 in mapping and len(mapping) >= _NAMES_ENOUGH:
                return mapping, used, unmapped
        mapping, _ = map_by_shape(bones or [], np.eye(4) if world is None else world, skeleton)
        return mapping, 'SHAPE', [joint for j, joint in enumerate(skeleton.joint_names) if j not in mapping]
    if preset == 'AUTO':
        keys = ("REFERENCE", "MIXAMO", "RIGIFY", "UNREAL")
        preset = max(keys, key=lambda key: len(find_mapping(bone_names, key, skeleton)[0]))
    if preset not in presets:
        raise ModdmError(f"unknown rig preset '{preset}'; use one of {', '.join(p[0] for p in PRESETS)}")
    table = presets[preset]
    mapping = {}
    for j, joint in enumerate(skeleton.joint_names):
        bone = _match(table[joint], set(bone_names))
        if bone is not None:
            mapping[j] = bone
    unmapped = [joint for j, joint in enumerate(skeleton.joint_names) if j not in mapping]
    return mapping, preset, unmapped


def _rotation(matrix3):
    return np.array(Matrix(matrix3.tolist()).to_quaternion())


class RigBinding:
    """An armature bound to the skeleton: its mapped bones, its rest pose in reference axes (for the solver's
    custom-rest solve) and, per mapped bone, the rest-frame conjugation into Blender bone space."""

    def __init__(self, obj, preset='AUTO'):
        if obj is None or obj.type != 'ARMATURE':
            raise ModdmError("select an armature (or create the reference armature) as the target")
        self.object = obj
        self.skeleton = skeleton = Skeleton()
        world = np.array(obj.matrix_world)
        self.mapping, self.preset, self.unmapped = find_mapping(obj.data.bones.keys(), preset, skeleton,
                                                                list(obj.data.bones), world)
        fix = ("In the moddm panel, set 'Bone names' to the rig's naming (Mixamo, Rigify, Unreal), or to 'By shape' "
               "after parenting the thighs and the lowest spine bone to the hips bone")
        if 0 not in self.mapping or len(self.mapping) < 8:
            why = map_by_shape(list(obj.data.bones), world, skeleton)[1] if self.preset == 'SHAPE' else ""
            what = (f"has no bone for the pelvis with preset {self.preset}" if 0 not in self.mapping else
                    f"matches only {len(self.mapping)} of {skeleton.count} joints with preset {self.preset}")
            raise ModdmError(f"armature '{obj.name}' {what}" + (f" ({why})" if why else "") +
                             f"; missing: {', '.join(self.unmapped)}. {fix}")
        self.world_inverse = np.linalg.inv(world)
        world_rotation = np.array(obj.matrix_world.to_3x3().normalized())
        bones = {j: obj.data.bones[name] for j, name in self.mapping.items()}
        joint_of = {name: j for j, name in self.mapping.items()}

        # Rest pose in reference axes (metres, world scale); unmapped joints follow the reference offsets.
        heads_world = {j: (world @ np.append(np.array(b.head_local), 1.0))[:3] for j, b in bones.items()}
        rest = np.zeros((skeleton.count, 3))
        ref = skeleton.rest_positions
        ratios = [np.linalg.norm(heads_world[j] - heads_world[p]) / np.linalg.norm(ref[j] - ref[p])
                  for j, p in enumerate(skeleton.parents) if p >= 0 and j in bones and p in bones]
        self.scale = float(np.median(ratios)) if ratios else 1.0
        # Root motion follows the legs: the rig's hip -> knee -> ankle length against the reference's.
        names = skeleton.joint_names
        legs = [[names.index(f"{side}_{part}") for part in ("hip", "knee", "ankle")] for side in ("left", "right")]
        legs = [leg for leg in legs if all(j in bones for j in leg)]
        if legs:
            rig_leg = np.mean([sum(np.linalg.norm(heads_world[b] - heads_world[a]) for a, b in zip(leg, leg[1:]))
                               for leg in legs])
            ref_leg = np.mean([sum(np.linalg.norm(ref[b] - ref[a]) for a, b in zip(leg, leg[1:])) for leg in legs])
            self.scale = float(rig_leg / ref_leg)
        if abs(self.scale - 1.0) < 1e-4:
            self.scale = 1.0
        for j, p in enumerate(skeleton.parents):
            if j in bones:
                rest[j] = H3D_TO_BLENDER.T @ heads_world[j]
            else:
                rest[j] = (rest[p] if p >= 0 else 0.0) + (ref[j] - (ref[p] if p >= 0 else 0.0)) * self.scale
        # The solve needs only the rig's bone directions: give it those with the motion's (reference) bone
        # lengths, since the native custom-rest solve loses bone directions when rest lengths differ.
        self.rest = np.zeros_like(rest)
        for j, p in enumerate(skeleton.parents):
            if p >= 0:
                direction = rest[j] - rest[p]
                if np.linalg.norm(direction) < 1e-6:
                    raise ModdmError(f"bones for '{skeleton.joint_names[p]}' and '{skeleton.joint_names[j]}' start at "
                                     f"the same point in armature '{obj.name}'; check the bone mapping")
                self.rest[j] = self.rest[p] + direction / np.linalg.norm(direction) * np.linalg.norm(ref[j] - ref[p])
        self.rest += rest[0]

        # Bone j carries the world rotation G_j of the solver's bone leaving joint j. Its pose rotation is
        # B = m^-1 (G_a^-1 G_j) m, m = rotation (reference axes -> world -> bone rest), a = the nearest
        # mapped ancestor in the rig (bones between them stay at rest).
        self.to_armature = world_rotation.T @ H3D_TO_BLENDER  # reference axes -> armature axes
        self.carried, self.conjugation, self.ancestor = {}, {}, {}
        self.rest_head, self.rest_rotation, self.connected = {}, {}, {}
        for j, bone in bones.items():
            bone_rest = np.array(bone.matrix_local.to_3x3().normalized())
            self.carried[j] = skeleton.carried_bone(j)
            self.conjugation[j] = _rotation(self.to_armature.T @ bone_rest)
            self.rest_head[j], self.rest_rotation[j] = np.array(bone.head_local), bone_rest
            self.connected[j] = bone.use_connect
            parent = bone.parent
            while parent is not None and parent.name not in joint_of:
                parent = parent.parent
            self.ancestor[j] = joint_of[parent.name] if parent is not None else None
        if self.connected[0]:
            raise ModdmError(f"the pelvis bone '{self.mapping[0]}' is connected to its parent, so it cannot move; "
                             "disconnect it in Edit Mode")
        # A rig with the reference skeleton's proportions also gets its other free bones' offsets keyed, so
        # every joint lands exactly (the solver's pelvis and chest branch into bones of their own).
        lengths = [abs(np.linalg.norm(rest[j] - rest[p]) - np.linalg.norm(ref[j] - ref[p]))
                   for j, p in enumerate(skeleton.parents) if p >= 0]
        self.exact = len(bones) == skeleton.count and max(lengths) < 1e-3
        self.located = [j for j in bones if j == 0 or (self.exact and not self.connected[j])]

        # The rig's floor: the lowest point (world z) of its feet at rest, a foot being the ankle's bone and every
        # bone under it. Each foot point moves with the nearest mapped bone at or above it.
        self.world = world
        self.feet = {}
        for side in ("left", "right"):
            ankle = names.index(f"{side}_ankle")
            if ankle not in bones:
                continue
            points, stack = [], [bones[ankle]]
            while stack:
                bone = stack.pop()
                stack.extend(bone.children)
                driver = bone
                while driver.name not in joint_of:
                    driver = driver.parent
                for point in (bone.head_local, bone.tail_local):
                    points.append((joint_of[driver.name], np.array(point)))
            self.feet[side] = points
        rest_points = [p for points in self.feet.values() for _, p in points] or \
            [np.array(b.head_local) for b in bones.values()]
        self.floor = float(min((world @ np.append(p, 1.0))[2] for p in rest_points))
        self.rest_pelvis_world = heads_world[0]
        # Mapped joints from the pelvis down to each mapped joint (the pelvis excluded).
        self.path = {}
        for j in bones:
            chain, k = [], j
            while k is not None and k != 0:
                chain.append(k)
                k = self.ancestor[k]
            self.path[j] = chain[::-1]

    def report(self):
        text = f"rig preset {self.preset}: {len(self.mapping)}/{self.skeleton.count} joints mapped"
        if self.unmapped:
            text += f"; unmapped: {', '.join(self.unmapped)}"
        return text
