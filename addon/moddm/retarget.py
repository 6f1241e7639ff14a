"""Which bone of an armature plays each skeleton joint, and the armature described to the native rig-pose stage
(rest heads and frames, mapped ancestors, feet), which turns motion into that armature's pose-bone keys."""
import json
import os

import numpy as np

from .native import H3D_TO_BLENDER, ModdmError, Skeleton, require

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


# Constraints that set a bone's rotation or place from other bones, overriding its own keys.
_DRIVING = {'COPY_TRANSFORMS', 'COPY_ROTATION', 'CHILD_OF', 'DAMPED_TRACK', 'TRACK_TO', 'LOCKED_TRACK', 'STRETCH_TO',
            'IK', 'ARMATURE', 'TRANSFORM'}


def _driving_constraints(pose_bone):
    return [c for c in pose_bone.constraints if c.type in _DRIVING and not c.mute and c.influence > 0.0]


class RigBinding:
    """An armature bound to the skeleton: its mapped bones, described to the native rig-pose stage (self.rig) by
    their rest heads and frames, mapped ancestors and feet."""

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
        driven = [name for name in self.mapping.values() if _driving_constraints(obj.pose.bones[name])]
        if driven:
            raise ModdmError(
                f"armature '{obj.name}': bones {', '.join(driven[:4])}{' ...' if len(driven) > 4 else ''} follow other "
                "bones through constraints (as a generated Rigify rig's DEF- bones follow its controls), so keys on "
                "them would have no effect. Generate onto a rig whose mapped bones are free: the metarig, or a copy "
                "with those constraints removed")
        bones = {j: obj.data.bones[name] for j, name in self.mapping.items()}
        joint_of = {name: j for j, name in self.mapping.items()}
        # Each mapped bone hangs from its nearest mapped ancestor (bones between them stay at rest).
        described = []
        for j, bone in bones.items():
            parent = bone.parent
            while parent is not None and parent.name not in joint_of:
                parent = parent.parent
            described.append(dict(joint=j, ancestor=joint_of[parent.name] if parent is not None else None,
                                  head=np.array(bone.head_local), frame=np.array(bone.matrix_local.to_3x3().normalized()),
                                  connected=bone.use_connect))
        # A foot: the ankle's bone and every bone under it, each point moving with the nearest mapped bone at or
        # above it; the lowest at rest is the rig's floor.
        feet = []
        for side in ("left", "right"):
            ankle = skeleton.joint_names.index(f"{side}_ankle")
            points, stack = [], [bones[ankle]] if ankle in bones else []
            while stack:
                bone = stack.pop()
                stack.extend(bone.children)
                driver = bone
                while driver.name not in joint_of:
                    driver = driver.parent
                points += [(joint_of[driver.name], np.array(p)) for p in (bone.head_local, bone.tail_local)]
            feet.append(points)
        self.bone_joints = [d["joint"] for d in described]
        try:
            self.rig = require("Rig")(described, world, H3D_TO_BLENDER, feet)
        except (RuntimeError, ValueError) as error:
            raise ModdmError(f"armature '{obj.name}' (pelvis bone '{self.mapping[0]}'): {error}") from None
        self.scale, self.exact = self.rig.scale, self.rig.exact
        self.located = [j for j, located in zip(self.bone_joints, self.rig.located) if located]
        self.rest = np.asarray(self.rig.solve_rest)  # reference axes, reference bone lengths
        self.offset = np.zeros(3)

    def report(self):
        text = f"rig preset {self.preset}: {len(self.mapping)}/{self.skeleton.count} joints mapped"
        if self.unmapped:
            text += f"; unmapped: {', '.join(self.unmapped)}"
        return text
