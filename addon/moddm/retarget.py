"""Which bone of an armature plays each skeleton joint, and the armature described to the native rig-pose stage
(rest heads and frames, mapped ancestors, feet), which turns motion into that armature's pose-bone keys."""
import bpy
import numpy as np

from .native import H3D_TO_BLENDER, ModdmError, Skeleton, require

# Mappings that are no name preset; the name presets come from the native module (native/data/presets).
_BY_SHAPE = ('SHAPE', "By shape", "Map the bones by the rig's shape: the hips bone with the two legs and the spine "
             "as children, legs as chains ending in feet, the spine up to the head, the arms by their side")
_AUTO = ('AUTO', "Auto", "Pick the preset whose bone names match the most joints, else map the rig by its shape")
_USER = ('USER', "Own preset file", "The preset file chosen below (the JSON schema of native/data/presets)")
# AUTO takes the best name preset when it maps the pelvis and at least this many joints, else the rig's shape.
_NAMES_ENOUGH = 16


def preset_id(name):
    """The panel's id of a native preset: 'rigify-generated' -> 'RIGIFY_GENERATED'."""
    return name.upper().replace("-", "_")


def presets():
    """{id: preset} of the native module's rig presets: dicts of name, label, description, joints {joint: [bone
    names]}, head_at, followers, properties (see _moddm.rig_presets)."""
    return {preset_id(p["name"]): p for p in require("rig_presets")()}


def read_preset(path):
    """A user's preset file, validated by the native reader; a ModdmError says what is wrong."""
    if not path:
        raise ModdmError("no preset file chosen: pick one under 'Own preset file' in the moddm panel")
    try:
        return require("read_rig_preset")(path)
    except RuntimeError as error:
        raise ModdmError(str(error)) from None


def preset_items():
    """(id, label, description) for the panel: Auto, the native presets, By shape, the user's file."""
    try:
        named = [(key, p["label"], p["description"]) for key, p in presets().items()]
    except ModdmError:
        named = []
    return [_AUTO] + named + [_BY_SHAPE, _USER]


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
        """A chain from `name` of at least three bones going down (thigh, shin, foot), else None. A two-bone leg
        takes the bone called foot (or ankle) that starts where its shin ends, wherever that bone hangs (a game
        rig's IK foot under the root)."""
        chain = self.chain(name, lambda c: -self.head[c][2])[:3]
        if len(chain) == 2:
            chain += self.loose_foot(chain[1])
        toes = self.children(chain[-1]) if len(chain) == 3 else []
        if toes:  # the toe: the foot's child reaching furthest forward (-Y), not a heel bone
            chain.append(min(toes, key=lambda c: self.tail[c][1]))
        if len(chain) < 3:
            return None
        drops = [self.head[a][2] - self.head[b][2] for a, b in zip(chain, chain[1:3])]
        return chain if min(drops) > 0.1 * self.size else None

    def loose_foot(self, shin):
        """[the bone named as a foot nearest the shin's end, within a tenth of the rig's size], else []."""
        below = set(self.chain(shin, lambda c: 0.0))
        near = [b for b in self.bones if b not in below and ("foot" in _plain(b) or "ankle" in _plain(b))
                and np.linalg.norm(self.head[b] - self.tail[shin]) < 0.1 * self.size]
        return [min(near, key=lambda b: np.linalg.norm(self.head[b] - self.tail[shin]))] if near else []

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
        return {}, ("found no hips bone with two legs (chains of three bones going down: thigh, shin, foot, or "
                    "thigh and shin with a bone called foot where the shin ends) and the spine as children")
    hips, legs, spine_root = found
    mapping = {0: hips}
    for leg in legs:
        side = "left" if shape.head[leg[1]][0] > shape.head[hips][0] else "right"
        for part, bone in zip(("hip", "knee", "ankle", "foot"), leg):
            mapping[names[f"{side}_{part}"]] = bone
    # The spine goes up to the chest, the first bone with arms (side chains) and a child going up.
    spine = []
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


def _by_names(bone_names, preset, skeleton):
    mapping, used = {}, set()
    for j, joint in enumerate(skeleton.joint_names):
        bone = _match(preset["joints"].get(joint, []), set(bone_names) - used)
        if bone is not None:
            mapping[j] = bone
            used.add(bone)
    return mapping


def find_mapping(bone_names, preset, skeleton, bones=None, world=None, free=None):
    """(mapping joint index -> bone name, preset id used, names of unmapped joints). preset: an id of presets(),
    'AUTO', 'SHAPE', or a preset dict (a user's file). bones / world: the armature's bones and world matrix,
    which AUTO and SHAPE map by the rig's shape when no name preset fits; free(bone name): whether keys on a bone
    take effect, so AUTO prefers presets naming free bones (a generated Rigify rig's controls, not its DEF-)."""
    def unmapped(mapping):
        return [joint for j, joint in enumerate(skeleton.joint_names) if j not in mapping]
    if preset == 'SHAPE':
        mapping, _ = map_by_shape(bones or [], np.eye(4) if world is None else world, skeleton)
        return mapping, 'SHAPE', unmapped(mapping)
    if isinstance(preset, dict):
        mapping = _by_names(bone_names, preset, skeleton)
        return mapping, preset["name"], unmapped(mapping)
    table = presets()
    if preset == 'AUTO':
        def score(key):
            mapping = _by_names(bone_names, table[key], skeleton)
            return sum(1 for bone in mapping.values() if free is None or free(bone)), len(mapping)
        best = max(table, key=score)
        mapping = _by_names(bone_names, table[best], skeleton)
        if bones is None or (0 in mapping and len(mapping) >= _NAMES_ENOUGH):
            return mapping, best, unmapped(mapping)
        return find_mapping(bone_names, 'SHAPE', skeleton, bones, world)
    if preset not in table:
        known = ", ".join(item[0] for item in preset_items())
        raise ModdmError(f"unknown rig preset '{preset}'; use one of {known}")
    mapping = _by_names(bone_names, table[preset], skeleton)
    return mapping, preset, unmapped(mapping)


def vrm_overrides(humanoid, bone_names, skeleton):
    """({joint name: bone name}, [why each other joint is unmapped]) from a VRM humanoid table ({VRM bone: bone
    name}, vrm.read_humanoid). The vrm preset lists each joint's VRM humanoid bone (hips, leftUpperArm, ...) among
    its names, so that correspondence is kept once, as data."""
    names = presets()["VRM"]["joints"]
    chosen, missing = {}, []
    for joint in skeleton.joint_names:
        vrm_bone = next((name for name in names.get(joint, []) if name in humanoid), None)
        if vrm_bone is None:
            missing.append(f"{joint} (not in the humanoid table)")
        elif humanoid[vrm_bone] not in bone_names:
            missing.append(f"{joint} ({vrm_bone}'s node '{humanoid[vrm_bone]}' is no bone of the armature)")
        else:
            chosen[joint] = humanoid[vrm_bone]
    return chosen, missing


# Per foot, the lowest vertices at rest of the mesh skinned to it stand for its sole.
_SOLE_VERTICES = 64


def _soles(obj, feet):
    """Per foot, [(joint, armature-space point)] of the sole of the meshes obj deforms: their lowest vertices at rest
    whose strongest weight is on one of the foot's bones (feet: per foot, {bone name: the joint carrying it}). A
    mesh's sole, not its bones, stands on the floor: an ankle bone set high above a long heel (Unreal's mannequin)
    would put the heel into the floor."""
    found = [[] for _ in feet]
    for mesh in bpy.data.objects:
        if mesh.type != 'MESH' or not any(m.type == 'ARMATURE' and m.object == obj for m in mesh.modifiers):
            continue
        # vertex group index -> (foot, joint)
        carried = {g.index: (side, foot[g.name]) for g in mesh.vertex_groups
                   for side, foot in enumerate(feet) if g.name in foot}
        if not carried:
            continue
        world = np.array(mesh.matrix_world)
        for vertex in mesh.data.vertices:
            strongest = max(vertex.groups, key=lambda g: g.weight, default=None)
            if strongest is not None and strongest.group in carried:
                side, joint = carried[strongest.group]
                found[side].append((joint, world @ np.append(np.array(vertex.co), 1.0)))
    to_armature = np.linalg.inv(np.array(obj.matrix_world))
    return [[(joint, (to_armature @ point)[:3]) for joint, point in sorted(points, key=lambda item: item[1][2])
             [:_SOLE_VERTICES]] for points in found]  # the lowest in world height


# Constraints that set a bone's rotation or place from other bones, overriding its own keys.
_DRIVING = {'COPY_TRANSFORMS', 'COPY_ROTATION', 'CHILD_OF', 'DAMPED_TRACK', 'TRACK_TO', 'LOCKED_TRACK', 'STRETCH_TO',
            'IK', 'ARMATURE', 'TRANSFORM'}


def _driving_constraints(pose_bone):
    return [c for c in pose_bone.constraints if c.type in _DRIVING and not c.mute and c.influence > 0.0]


def _copied(pose_bone):
    """The bone whose transform pose_bone copies whole (a Rigify ORG- bone copying its control), else None."""
    for c in pose_bone.constraints:
        if c.type == 'COPY_TRANSFORMS' and not c.mute and c.influence >= 1.0 and c.target == pose_bone.id_data:
            return c.subtarget or None
    return None


class RigBinding:
    """An armature bound to the skeleton: its mapped bones, described to the native rig-pose stage (self.rig) by
    their rest heads and frames, mapped ancestors and feet. preset: an id of presets(), 'AUTO', 'SHAPE', or a
    preset dict (a user's file); overrides: {joint name: bone name} replacing the preset's choice."""

    def __init__(self, obj, preset='AUTO', overrides=None):
        if obj is None or obj.type != 'ARMATURE':
            raise ModdmError("select an armature (or create the reference armature) as the target")
        self.object = obj
        self.skeleton = skeleton = Skeleton()
        world = np.array(obj.matrix_world)

        def free(name):
            return not _driving_constraints(obj.pose.bones[name])
        self.mapping, self.preset, _ = find_mapping(obj.data.bones.keys(), preset, skeleton, list(obj.data.bones),
                                                    world, free)
        table = preset if isinstance(preset, dict) else presets().get(self.preset, {})
        for joint, bone in (overrides or {}).items():
            if joint not in skeleton.joint_names:
                raise ModdmError(f"bone map of '{obj.name}': '{joint}' is no joint ({', '.join(skeleton.joint_names)})")
            if bone not in obj.data.bones:
                raise ModdmError(f"bone map of '{obj.name}': joint {joint} names bone '{bone}', which the rig lacks")
            j = skeleton.joint_names.index(joint)
            self.mapping = {k: b for k, b in self.mapping.items() if b != bone or k == j}
            self.mapping[j] = bone
        self.unmapped = [joint for j, joint in enumerate(skeleton.joint_names) if j not in self.mapping]
        fix = ("In the moddm panel, set 'Rig preset' to the rig's naming (Mixamo, Rigify, Unreal, VRM, ...) or pick "
               "the missing bones under 'Bone map', or set 'By shape' after parenting the thighs and the lowest "
               "spine bone to the hips bone")
        if 0 not in self.mapping or len(self.mapping) < 8:
            why = map_by_shape(list(obj.data.bones), world, skeleton)[1] if self.preset == 'SHAPE' else ""
            what = (f"has no bone for the pelvis with preset {self.preset}" if 0 not in self.mapping else
                    f"matches only {len(self.mapping)} of {skeleton.count} joints with preset {self.preset}")
            raise ModdmError(f"armature '{obj.name}' {what}" + (f" ({why})" if why else "") +
                             f"; missing: {', '.join(self.unmapped)}. {fix}")
        followers = {f["bone"]: skeleton.joint_names.index(f["turns_with"]) for f in table.get("followers", [])
                     if f["bone"] in obj.data.bones and skeleton.joint_names.index(f["turns_with"]) in self.mapping}
        driven = [name for name in list(self.mapping.values()) + list(followers) if not free(name)]
        if driven:
            hint = (" Choose 'Rigify (generated rig)' under 'Rig preset' to key its FK controls instead"
                    if "torso" in obj.data.bones and "DEF-spine" in obj.data.bones else
                    " Generate onto a rig whose mapped bones are free, or a copy with those constraints removed")
            raise ModdmError(
                f"armature '{obj.name}': bones {', '.join(driven[:4])}{' ...' if len(driven) > 4 else ''} follow other "
                "bones through constraints (as a generated Rigify rig's DEF- bones follow its controls), so keys on "
                "them would have no effect." + hint)
        bones = {j: obj.data.bones[name] for j, name in self.mapping.items()}
        joint_of = {name: j for j, name in self.mapping.items()}
        turns = dict(joint_of, **followers)

        def ancestor(bone):
            """The joint whose turn the bone's parent chain carries: its nearest mapped (or follower) ancestor,
            a bone copying one counting as it; bones between stay at rest."""
            parent = bone.parent
            while parent is not None:
                j = turns.get(parent.name, turns.get(_copied(obj.pose.bones[parent.name])))
                if j is not None:
                    return j
                parent = parent.parent
            return None
        head_at = table.get("head_at", {})
        # Where each joint is: its bone's head, or the preset's head_at bone where the control sits elsewhere.
        self.places = {j: head_at.get(skeleton.joint_names[j], bone.name) for j, bone in bones.items()}
        self.places = {j: name if name in obj.data.bones else bones[j].name for j, name in self.places.items()}

        def at_rest(bone):
            """Whether every bone above it stays at rest: unmapped, no follower, nothing driving it."""
            return all(p.name not in turns and free(p.name) for p in bone.parent_recursive)
        described = []
        for j, bone in bones.items():
            place = obj.data.bones[self.places[j]]
            carried_by = ancestor(bone)
            # A bone with nothing mapped above it other than the pelvis (a foot under the root) is placed where its
            # limb ends and turned on its own.
            described.append(dict(joint=j, ancestor=carried_by, head=np.array(place.head_local),
                                  frame=np.array(bone.matrix_local.to_3x3().normalized()), connected=bone.use_connect,
                                  floating=j != 0 and carried_by is None and at_rest(bone)))
        self.followers = list(followers)
        follower_specs = [dict(turns_with=followers[name], ancestor=ancestor(obj.data.bones[name]),
                               frame=np.array(obj.data.bones[name].matrix_local.to_3x3().normalized()))
                          for name in self.followers]
        # Custom properties keyed with the motion (a Rigify rig's IK/FK switches set to FK), where the rig has them.
        self.properties = [(p["bone"], p["property"], p["value"]) for p in table.get("properties", [])
                           if p["bone"] in obj.pose.bones and p["property"] in obj.pose.bones[p["bone"]]]
        # A foot: the ankle's bone and every bone under it, each point moving with the nearest mapped bone at or
        # above it, and the sole of the mesh skinned to them; the lowest at rest is the rig's floor.
        feet, carried_feet = [], []
        for side in ("left", "right"):
            ankle = skeleton.joint_names.index(f"{side}_ankle")
            points, carried, stack = [], {}, [bones[ankle]] if ankle in bones else []
            while stack:
                bone = stack.pop()
                stack.extend(bone.children)
                driver = bone
                while driver.name not in joint_of:
                    driver = driver.parent
                carried[bone.name] = joint_of[driver.name]
                points += [(carried[bone.name], np.array(p)) for p in (bone.head_local, bone.tail_local)]
            feet.append(points)
            carried_feet.append(carried)
        feet = [points + sole for points, sole in zip(feet, _soles(obj, carried_feet))]
        self.bone_joints = [d["joint"] for d in described]
        try:
            self.rig = require("Rig")(described, world, H3D_TO_BLENDER, feet, follower_specs)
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
