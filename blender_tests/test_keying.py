"""Reference armature, keying accuracy, action handling, resampling, foot contacts, retargeting."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from harness import (MODEL_DIR, PREFERENCES as preferences, SOURCE_DIR, Suite, compat, fixture_features,  # noqa: E402
                     have_generator, mixamo_rig, native, world_heads)

from moddm import generation, keying  # noqa: E402
from moddm.armature import create_reference_armature, rest_heads  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

TOLERANCE = 0.01  # metres
skeleton = native.Skeleton()


def key_fixture(obj, foot_contacts=False, match_scene_fps=True, name="a person walks"):
    features = fixture_features()
    binding = RigBinding(obj, 'AUTO')
    action = generation.apply_features(bpy.context.scene, binding, features, name, foot_contacts, match_scene_fps)
    return binding, action, generation.decode(features, skeleton, foot_contacts)


def heads_by_joint(obj, frames):
    order = [obj.pose.bones.find(name) for name in skeleton.joint_names]
    return world_heads(obj, frames)[:, order]


def test_reference_armature():
    obj = create_reference_armature(bpy.context)
    bones = [obj.data.bones[name] for name in skeleton.joint_names]
    assert len(obj.data.bones) == skeleton.count
    for j, p in enumerate(skeleton.parents):
        assert (bones[j].parent.name if bones[j].parent else None) == (skeleton.joint_names[p] if p >= 0 else None)
    heads = np.array([b.head_local for b in bones])
    assert np.abs(heads - rest_heads(skeleton)).max() < 1e-6
    assert abs(heads[:, 2].min()) < 1e-6, "feet on the floor"
    # Y-up +Z-forward -> Z-up -Y-forward: the head is above the pelvis, left hip at +x, toes towards -Y.
    names = skeleton.joint_names
    assert heads[names.index("head"), 2] > heads[0, 2] + 0.4
    assert heads[names.index("left_hip"), 0] > 0.05
    assert heads[names.index("left_foot"), 1] < heads[names.index("left_ankle"), 1] - 0.05
    mesh = [c for c in obj.children if c.type == 'MESH']
    assert len(mesh) == 1 and mesh[0].modifiers[0].type == 'ARMATURE' and mesh[0].modifiers[0].object == obj
    assert sorted(g.name for g in mesh[0].vertex_groups) == sorted(names)
    assert len(mesh[0].data.vertices) > 500


def test_fixture_keys_reproduce_joints():
    obj = create_reference_armature(bpy.context)
    _, action, joints = key_fixture(obj)
    scene = bpy.context.scene
    frames = joints.shape[0]
    assert scene.render.fps == 20 and scene.frame_start == 1 and scene.frame_end == frames
    assert tuple(action.frame_range) == (1.0, float(frames))
    heads = heads_by_joint(obj, range(1, frames + 1))
    error = np.linalg.norm(heads - native.to_blender(joints), axis=-1)
    print(f"  fixture: {frames} frames, max joint error {error.max() * 1000:.3f} mm, mean {error.mean() * 1000:.3f} mm")
    assert error.max() < TOLERANCE
    # The motion really moves: the pelvis travels.
    assert np.ptp(heads[:, 0, :2], axis=0).max() > 0.5


def test_existing_action_preserved():
    obj = create_reference_armature(bpy.context)
    old, new_fcurve = keying.new_action(obj, "hand keyed")
    old.use_fake_user = False  # as an action keyed by hand: keying a new one must keep it
    new_fcurve('pose.bones["head"].rotation_quaternion', 0, "head").keyframe_points.insert(1, 0.5)
    _, first, _ = key_fixture(obj, name="walk one")
    _, second, _ = key_fixture(obj, name="walk one")
    assert obj.animation_data.action == second and second != first
    assert first.name == "walk one" and second.name.startswith("walk one") and second.name != first.name
    assert old.name in bpy.data.actions and old.use_fake_user and first.use_fake_user
    [curve] = compat.action_fcurves(old)
    assert curve.keyframe_points[0].co[1] == 0.5


def test_resample_to_scene_rate():
    obj = create_reference_armature(bpy.context)
    scene = bpy.context.scene
    scene.render.fps = 30
    _, action, joints = key_fixture(obj, match_scene_fps=False)
    frames = joints.shape[0]
    expected = (frames - 1) * 3 // 2 + 1
    assert scene.render.fps == 30 and scene.frame_end == expected
    assert tuple(action.frame_range) == (1.0, float(expected))
    # Frame 1 + 3k is motion frame 2k exactly.
    ks = np.arange(0, (expected - 1) // 3 + 1)
    heads = heads_by_joint(obj, 1 + 3 * ks)
    error = np.linalg.norm(heads - native.to_blender(joints[2 * ks]), axis=-1)
    assert error.max() < TOLERANCE, error.max()


def test_foot_contacts_pin_planted_feet():
    features = fixture_features()
    raw = native.features_to_joints(features)
    contact = features[:, native.feature_slice("foot_contact")] > 0.5
    pinned = native.pin_feet(raw, features[:, native.feature_slice("foot_contact")])
    max_hold, max_turn = native.require("FOOT_MAX_HOLD"), native.require("FOOT_MAX_TURN")
    names = skeleton.joint_names
    for side, channels in (("left", (0, 1)), ("right", (2, 3))):
        hip, knee, ankle, foot = (names.index(f"{side}_{p}") for p in ("hip", "knee", "ankle", "foot"))
        for channel, joint in zip(channels, (ankle, foot)):
            held = contact[1:, channel] & contact[:-1, channel]  # down on consecutive frames
            before = np.linalg.norm(np.diff(raw[:, joint][:, [0, 2]], axis=0), axis=1)[held]
            after = np.linalg.norm(np.diff(pinned[:, joint][:, [0, 2]], axis=0), axis=1)[held]
            print(f"  {names[joint]}: {held.sum()} planted frame pairs, slide mean {before.mean() * 1000:.2f} -> "
                  f"{after.mean() * 1000:.2f} mm, max {before.max() * 1000:.1f} -> {after.max() * 1000:.1f} mm")
            print(f"    held still (< 1 mm) on {(after < 1e-3).mean() * 100:.0f} % of them")
            assert held.sum() > 50
            # The hold gives where the motion's own foot strays more than MAX_HOLD (contacts are labelled by a
            # velocity threshold, so some labelled frames move by centimetres) or the straight leg cannot reach.
            assert after.mean() < 0.6 * before.mean()
            assert (after < 1e-3).mean() > 0.5
            stray = np.linalg.norm((pinned[:, joint] - raw[:, joint])[:, [0, 2]], axis=1)
            assert stray.max() < max_hold * (1.0 + max_turn) + 0.02, stray.max()
        for a, b in ((hip, knee), (knee, ankle), (ankle, foot)):
            lengths = np.linalg.norm(pinned[:, a] - pinned[:, b], axis=-1)
            original = np.linalg.norm(raw[:, a] - raw[:, b], axis=-1)
            assert np.abs(lengths - original).max() < 1e-6
    untouched = [j for j in range(skeleton.count) if not any(names[j].endswith(p) for p in ("knee", "ankle", "foot"))]
    assert np.abs(pinned[:, untouched] - raw[:, untouched]).max() == 0.0
    # Keyed with cleanup on, the rig follows the pinned joints.
    obj = create_reference_armature(bpy.context)
    _, _, joints = key_fixture(obj, foot_contacts=True)
    assert np.abs(joints - pinned).max() < 1e-9
    heads = heads_by_joint(obj, range(1, len(joints) + 1))
    assert np.linalg.norm(heads - native.to_blender(joints), axis=-1).max() < TOLERANCE


def test_retarget_mixamo_rig():
    obj = mixamo_rig()
    binding, action, joints = key_fixture(obj)
    assert binding.preset == "MIXAMO" and binding.unmapped == ["left_foot", "right_foot"]
    assert "unmapped: left_foot, right_foot" in binding.report()
    assert not binding.exact and binding.located == [0]
    frames = joints.shape[0]
    index = {j: obj.pose.bones.find(name) for j, name in binding.mapping.items()}
    heads = world_heads(obj, range(1, frames + 1))
    target = native.to_blender(joints)

    def angle(a, b):
        """Worst angle (degrees) over frames between rig vector a and motion vector b."""
        cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())

    def vectors(j, p):
        return heads[:, index[j]] - heads[:, index[p]], target[:, j] - target[:, p]

    # Bones along the chains follow the motion's directions; the pelvis and chest branch into bones whose rest
    # geometry differs between rig and data, so their lines (hips, collars) and the lowest spine bone are
    # checked with looser bounds.
    chains = [(j, p) for j, p in enumerate(skeleton.parents) if p > 0 and j == skeleton.primary_child(p)
              and j in binding.mapping]
    worst = max(angle(*vectors(j, p)) for j, p in chains)
    hips, spine, collars = angle(*vectors(1, 2)), angle(*vectors(3, 0)), angle(*vectors(13, 14))
    print(f"  mixamo rig: worst error {worst:.3f} deg over {len(chains)} chain bones; hip line {hips:.3f}, "
          f"lowest spine {spine:.2f}, collar line {collars:.2f} deg")
    assert len(chains) == 14 and worst < 1.0
    assert hips < 1.0 and spine < 5.0 and collars < 10.0
    pelvis = heads[:, index[0]]
    # Root motion scaled to the rig's size (1.15).
    assert np.abs(pelvis - target[:, 0] * binding.scale - binding.offset).max() < 1e-3
    assert abs(binding.scale - 1.15) < 1e-3


def test_preset_mappings():
    from moddm.retarget import find_mapping
    rigify = ["root", "DEF-spine", "DEF-spine.001", "DEF-spine.002", "DEF-spine.003", "DEF-spine.004",
              "DEF-spine.005", "DEF-spine.006"] + [f"DEF-{b}.{s}" for s in "LR" for b in
                                                    ("thigh", "shin", "foot", "toe", "shoulder", "upper_arm",
                                                     "forearm", "hand")]
    unreal = ["root", "pelvis", "spine_01", "spine_02", "spine_03", "neck_01", "head"] + \
        [f"{b}_{s}" for s in "lr" for b in ("thigh", "calf", "foot", "ball", "clavicle", "upperarm", "lowerarm", "hand")]
    mixamo = ["mixamorig1:" + b for b in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head")] + \
        ["mixamorig1:" + s + b for s in ("Left", "Right") for b in ("UpLeg", "Leg", "Foot", "ToeBase", "Shoulder",
                                                                    "Arm", "ForeArm", "Hand")]
    org = [b.replace("DEF-", "ORG-") for b in rigify if b != "DEF-spine.006"]
    for names, preset, unmapped in ((rigify, "RIGIFY", []), (unreal, "UNREAL", []), (mixamo, "MIXAMO", []),
                                    (org, "RIGIFY", ["head"]), (skeleton.joint_names, "REFERENCE", [])):
        mapping, used, missing = find_mapping(names, 'AUTO', skeleton)
        assert used == preset and missing == unmapped, (preset, used, missing)
        assert len(set(mapping.values())) == len(mapping)
    mapping, _, _ = find_mapping(rigify, 'RIGIFY', skeleton)
    assert mapping[0] == "DEF-spine" and mapping[skeleton.joint_names.index("left_wrist")] == "DEF-hand.L"
    mapping, _, _ = find_mapping(unreal, 'UNREAL', skeleton)
    assert mapping[skeleton.joint_names.index("right_knee")] == "calf_r"


def test_generated_motion_keys_reproduce_joints():
    request = generation.Request("a person walks forward and turns around", seconds=4.0, steps=20, seed=3)
    features = generation.generate(request, MODEL_DIR)[0]
    obj = create_reference_armature(bpy.context)
    binding = RigBinding(obj)
    generation.apply_features(bpy.context.scene, binding, features, request.prompt, False)
    joints = generation.decode(features, skeleton, False)
    heads = heads_by_joint(obj, range(1, len(joints) + 1))
    error = np.linalg.norm(heads - native.to_blender(joints), axis=-1)
    print(f"  generated: {len(joints)} frames, max joint error {error.max() * 1000:.3f} mm")
    assert error.max() < TOLERANCE


def test_generate_operator_variations():
    obj = create_reference_armature(bpy.context)
    old = bpy.data.actions.new("hand keyed")
    obj.animation_data_create().action = old
    settings = bpy.context.scene.moddm
    settings.prompt, settings.seconds, settings.variations, settings.steps = "a person jumps", 2.4, 2, 10
    settings.target = obj
    preferences.model_dir = MODEL_DIR
    try:
        assert bpy.ops.moddm.generate() == {'FINISHED'}
    finally:
        preferences.model_dir = ""
    names = sorted(a.name for a in bpy.data.actions if a != old)
    assert names == ["a person jumps #1", "a person jumps #2"], names
    assert obj.animation_data.action.name == "a person jumps #1" and old.use_fake_user
    assert bpy.context.scene.frame_end == 48 and bpy.context.scene.render.fps == 20


def test_unknown_words_reported():
    generation.generate(generation.Request("a person zigzagsqx quickly", seconds=2.4, steps=5), MODEL_DIR)
    report = generation.word_report(MODEL_DIR)
    assert "'zigzagsqx'" in report, report
    print(f"  {report}")


def test_coverage_warning_reaches_the_report():
    generation.generate(generation.Request("someone does a cartwheel", seconds=2.4, steps=5), MODEL_DIR)
    report = generation.word_report(MODEL_DIR)
    assert "warning: 'cartwheel' never appears in this model's training captions" in report, report
    assert generation.report_level(report) == 'WARNING'
    generation.generate(generation.Request("a person walks forward", seconds=2.4, steps=5), MODEL_DIR)
    assert generation.word_report(MODEL_DIR) == "", generation.word_report(MODEL_DIR)
    assert generation.report_level("") == 'INFO'
    print(f"  {report}")


def test_repertoire_report_of_a_model_that_reads_sentences():
    v4 = os.path.join(SOURCE_DIR, "models", "v4")
    generation.generate(generation.Request("a person walks forward, then rides a bicycle", seconds=6.0, steps=5), v4)
    report = generation.word_report(v4)
    assert report.startswith('warning: "a person rides a bicycle" is outside what this model knows'), report
    assert "Nearest things it can do:" in report and "walks forward" not in report.split("bicycle")[0], report
    assert generation.report_level(report) == 'WARNING'
    generation.generate(generation.Request("someone strolls along, then jogs ahead", seconds=6.0, steps=5), v4)
    assert generation.word_report(v4) == "", generation.word_report(v4)
    print(f"  {report[:160]}...")


def test_lengths_from_the_text_of_a_model_that_reads_sentences():
    v4 = os.path.join(SOURCE_DIR, "models", "v4")
    request = generation.Request("a person jogs forward, then a woman waves at a friend", steps=5,
                                 lengths_from_text=True)
    features = generation.generate(request, v4)
    parts = generation.clauses(v4, request.prompt, "auto")
    assert features.shape[1] == round(sum(s for _, s in parts) * 20), (features.shape, parts)
    assert parts[0][1] < 5.0 < parts[1][1], parts  # a jog lasts about 3 s, a wave about 7 s
    assert generation.lengths_from_text(True, generation.limits(v4))
    assert not generation.lengths_from_text(True, None), "a setting for a model not loaded yet holds nothing"
    v3_limits = generation.limits(os.path.join(SOURCE_DIR, "models", "default"))
    assert not generation.lengths_from_text(True, v3_limits)
    for wrong, message in ((dict(segments=[("a person jogs", 2.0)]), "segments have their own lengths"),
                           (dict(limits=v3_limits), "does not read sentences")):
        limits = wrong.pop("limits", None)
        try:
            generation.Request("a person jogs", lengths_from_text=True, **wrong).validate(limits)
        except generation.ModdmError as error:
            assert message in str(error), error
        else:
            raise AssertionError(f"lengths from the text with {wrong or 'v3'} must be refused")
    print(f"  {parts}")


def test_cancel_through_progress():
    calls = []

    def progress(done, total):
        calls.append((done, total))
        return done < 2
    request = generation.Request("a person walks", seconds=2.4, steps=20)
    try:
        generation.generate(request, MODEL_DIR, progress)
    except generation.ModdmError as error:
        assert "cancel" in str(error).lower(), error
    else:
        raise AssertionError("returning False from progress must cancel")
    assert calls and calls[-1][0] <= 3 and calls[-1][1] >= 2, calls


suite = Suite("test_keying")
for test in (test_reference_armature, test_fixture_keys_reproduce_joints, test_existing_action_preserved,
             test_resample_to_scene_rate, test_foot_contacts_pin_planted_feet, test_retarget_mixamo_rig,
             test_preset_mappings):
    suite.run(test)
for test in (test_generated_motion_keys_reproduce_joints, test_generate_operator_variations,
             test_unknown_words_reported, test_coverage_warning_reaches_the_report,
             test_repertoire_report_of_a_model_that_reads_sentences,
             test_lengths_from_the_text_of_a_model_that_reads_sentences, test_cancel_through_progress):
    if have_generator():
        suite.run(test)
    else:
        suite.skip(test, f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
suite.finish()
