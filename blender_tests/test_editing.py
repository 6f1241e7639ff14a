"""Reading a rig's action back as motion; continuing it, filling a gap and regenerating a frame range as new
actions that keep the original frames and leave the user's actions alone; undo; the errors for bad ranges."""
import os
import sys
import time
from types import SimpleNamespace

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import numpy as np  # noqa: E402
from harness import (MODEL_DIR, PREFERENCES as preferences, Suite, compat, fixture_features,  # noqa: E402
                     have_generator, mixamo_rig, native)

from moddm import editing, generation, readback  # noqa: E402
from moddm.keying import key_joints, resample  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

TOLERANCE = 0.01  # metres, as read back after keying
BLEND = editing.blend_frames()
skeleton = native.Skeleton()


def key(obj, features, name, foot_contacts=False):
    binding = RigBinding(obj)
    action = generation.apply_features(bpy.context.scene, binding, features, name, foot_contacts)
    return binding, action


def snapshot(action):
    """Every key of an action, to check it is left untouched."""
    return {(c.data_path, c.array_index): np.array([tuple(k.co) for k in c.keyframe_points]) for c in compat.action_fcurves(action)}


def same(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def settings_for(obj, prompt="a person waves with the right hand", seconds=2.0):
    settings = bpy.context.scene.moddm
    settings.target, settings.prompt, settings.seconds = obj, prompt, seconds
    settings.steps, settings.seed, settings.variations = 10, 1, 1
    settings.segments.clear()  # the scene's settings outlive harness.reset()
    settings.use_segments, settings.gap_from, settings.gap_to = False, None, None
    preferences.model_dir = MODEL_DIR
    return settings


def run(operator):
    started = time.perf_counter()
    result = operator()
    print(f"  {operator.idname_py()}: {result} in {time.perf_counter() - started:.1f} s")
    assert result == {'FINISHED'}, result


def frame_errors(a, b):
    """Worst joint distance per frame (metres)."""
    return np.linalg.norm(a - b, axis=-1).max(axis=1)


def test_readback_round_trip():
    obj = create_reference_armature(bpy.context)
    features = fixture_features()
    binding, action = key(obj, features, "walk")
    joints = generation.decode(features, skeleton, False)
    scene = bpy.context.scene
    scene.frame_set(7)
    started = time.perf_counter()
    motion = readback.read_action(scene, binding)
    seconds = time.perf_counter() - started
    error = frame_errors(motion.joints, joints)
    print(f"  reference rig: {len(joints)} frames read back in {seconds:.2f} s, max joint error "
          f"{error.max() * 1000:.4f} mm")
    assert motion.joints.shape == joints.shape and motion.first_frame == 1 and motion.fps == 20
    assert error.max() < 1e-4
    assert scene.frame_current == 7 and obj.animation_data.action == action
    # A part of the action, and an action that is not assigned (the assigned one stays).
    other = generation.apply_features(scene, binding, features[:60], "short", False)
    part = readback.read_action(scene, binding, action, frames=(11, 40))
    assert obj.animation_data.action == other and len(part.joints) == 30
    assert frame_errors(part.joints, joints[10:40]).max() < 1e-4
    # Keyed at 30 fps (resampled): read back at 20 fps again.
    scene.render.fps = 30
    generation.apply_features(scene, binding, features, "walk 30", False, match_scene_fps=False)
    motion = readback.read_action(scene, binding)
    # What resampling 20 -> 30 -> 20 fps linearly gives: exact on the frames both rates share.
    expected = resample(resample(joints, 20, 30), 30, 20)
    error = frame_errors(motion.joints, expected)
    print(f"  30 fps action read back at 20 fps: max joint error {error.max() * 1000:.4f} mm against the joints "
          f"resampled 20 -> 30 -> 20 fps, {frame_errors(motion.joints[::2], joints[::2]).max() * 1000:.4f} mm "
          "on the shared frames")
    assert motion.joints.shape == expected.shape and error.max() < 1e-4
    assert frame_errors(motion.joints[::2], joints[::2]).max() < 1e-4


def test_readback_mixamo_rig():
    obj = mixamo_rig()
    features = fixture_features()
    binding, _ = key(obj, features, "walk")
    joints = generation.decode(features, skeleton, False)
    motion = readback.read_action(bpy.context.scene, binding)
    # The rig's proportions differ: the pelvis path (root motion, scaled to the rig) comes back exactly.
    pelvis = np.abs(motion.joints[:, 0] - joints[:, 0]).max()
    print(f"  mixamo rig: pelvis path error {pelvis * 1000:.3f} mm")
    assert pelvis < 1e-3
    # Re-keyed onto the same rig, what was read back reproduces the rig's pose.
    key_joints(bpy.context.scene, binding, motion.joints, "again", 20)
    error = frame_errors(readback.read_action(bpy.context.scene, binding).joints, motion.joints)
    print(f"  mixamo rig: read back, keyed again, read back: max joint error {error.max() * 1000:.2f} mm")
    assert error.max() < TOLERANCE


def _continue(obj, features):
    binding, original = key(obj, features, "existing walk")
    before = readback.read_action(bpy.context.scene, binding).joints
    keys = snapshot(original)
    settings_for(obj)
    bpy.ops.ed.undo_push(message="before continue")
    run(bpy.ops.moddm.continue_action)
    new = obj.animation_data.action
    assert new != original and new.name == "a person waves with the right hand (continued)", new.name
    assert original.name in bpy.data.actions and same(snapshot(original), keys)
    assert readback.action_frames(new)[0] == readback.action_frames(original)[0] == 1
    after = readback.read_action(bpy.context.scene, binding).joints
    n = len(before)
    assert len(after) == n + 40, (len(after), n)
    error = frame_errors(after[:n], before)
    print(f"  kept frames: max error {error[:n - BLEND].max() * 1000:.3f} mm outside the blend, "
          f"{error[n - BLEND:].max() * 1000:.0f} mm inside it; seam step "
          f"{np.linalg.norm(after[n] - after[n - 1], axis=-1).max() * 1000:.0f} mm")
    assert error[:n - BLEND].max() < TOLERANCE
    # Undo takes the new action away and gives the rig its action back. (Headless Blender records no undo
    # step for an operator run from a script; the step the interface would push is pushed here.)
    name = obj.name
    bpy.ops.ed.undo_push(message="continue action")
    bpy.ops.ed.undo()
    obj = bpy.data.objects[name]
    assert "a person waves with the right hand (continued)" not in bpy.data.actions
    assert obj.animation_data.action.name == "existing walk"
    assert same(snapshot(bpy.data.actions["existing walk"]), keys)


def test_continue_reference_armature():
    _continue(create_reference_armature(bpy.context), fixture_features()[:100])


def test_continue_mixamo_rig():
    _continue(mixamo_rig(), fixture_features()[:100])


def test_regenerate_range_keeps_outside_frames():
    obj = create_reference_armature(bpy.context)
    binding, original = key(obj, fixture_features()[:140], "existing walk")
    before = readback.read_action(bpy.context.scene, binding).joints
    keys = snapshot(original)
    settings = settings_for(obj, "a person jumps")
    settings.range_start, settings.range_end = 41, 90
    run(bpy.ops.moddm.regenerate_range)
    new = obj.animation_data.action
    assert new.name == "a person jumps (regenerated)" and same(snapshot(original), keys)
    after = readback.read_action(bpy.context.scene, binding).joints
    assert len(after) == len(before), (len(after), len(before))
    error = frame_errors(after, before)
    inside = error[40:90]
    print(f"  regenerated frames 41-90: kept frames max error {error[:40 - BLEND].max() * 1000:.3f} / "
          f"{error[90 + BLEND:].max() * 1000:.3f} mm, regenerated part differs by up to {inside.max():.2f} m")
    assert error[:40 - BLEND].max() < TOLERANCE and error[90 + BLEND:].max() < TOLERANCE
    assert inside.max() > 0.05  # it really is new motion
    # A range from the action's first frame has kept motion after it only; the duration is not used.
    obj.animation_data.action = original
    settings.range_start, settings.range_end, settings.seconds = 1, 50, 0.0
    run(bpy.ops.moddm.regenerate_range)
    after = readback.read_action(bpy.context.scene, binding).joints
    error = frame_errors(after, before)
    assert len(after) == len(before) and error[50 + BLEND:].max() < TOLERANCE and error[:50].max() > 0.05


def test_fill_gap_between_actions():
    obj = create_reference_armature(bpy.context)
    features = fixture_features()
    binding, first = key(obj, features[:60], "walk start")
    _, second = key(obj, features[100:180], "walk end")
    a = readback.read_action(bpy.context.scene, binding, first).joints
    b = readback.read_action(bpy.context.scene, binding, second).joints
    keys = snapshot(first), snapshot(second)
    settings = settings_for(obj, "a person walks forward", seconds=2.0)
    settings.gap_mode, settings.gap_from, settings.gap_to = 'ACTIONS', first, second
    run(bpy.ops.moddm.fill_gap)
    new = obj.animation_data.action
    assert new.name == "a person walks forward (in-between)"
    assert same(snapshot(first), keys[0]) and same(snapshot(second), keys[1])
    joints = readback.read_action(bpy.context.scene, binding).joints
    assert len(joints) == len(a) + 40 + len(b), (len(joints), len(a), len(b))
    head, tail = frame_errors(joints[:len(a)], a), frame_errors(joints[-len(b):], b)
    print(f"  gap filled: start kept to {head[:-BLEND].max() * 1000:.3f} mm, end kept to "
          f"{tail[BLEND:].max() * 1000:.3f} mm")
    assert head[:-BLEND].max() < TOLERANCE and tail[BLEND:].max() < TOLERANCE


def test_segments_and_long_durations():
    obj = create_reference_armature(bpy.context)
    settings = settings_for(obj)
    settings.seconds = 12.0  # longer than one 9.8 s sampling window
    run(bpy.ops.moddm.generate)
    assert bpy.context.scene.frame_end == 240
    for caption, seconds in (("a person walks forward", 3.0), ("a person waves with the left hand", 2.0)):
        row = settings.segments.add()
        row.caption, row.seconds = caption, seconds
    settings.use_segments = True
    run(bpy.ops.moddm.generate)
    assert obj.animation_data.action.name.startswith("a person walks forward, then a person waves")
    assert bpy.context.scene.frame_end == 100
    assert generation.clauses(MODEL_DIR, "a person walks forward, then waves", 6.0) == \
        [("a person walks forward", 3.0), ("a person waves", 3.0)]


class Layout:
    """Stands in for a panel's layout headless (no window draws there): every prop and operator it is given
    must exist; labels are collected."""

    def __init__(self, labels):
        self.labels, self.enabled, self.scale_y = labels, True, 1.0

    def _child(self, *_args, **_kwargs):
        return Layout(self.labels)
    row = column = box = split = _child

    def prop(self, data, name, **_kwargs):
        assert name in data.bl_rna.properties, f"no property '{name}' on {data}"

    def operator(self, idname, **kwargs):
        category, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, category), name) and getattr(getattr(bpy.ops, category), name).poll
        self.labels.append(kwargs.get("text") or getattr(getattr(bpy.ops, category), name).get_rna_type().name)
        return SimpleNamespace()  # the operator's options the panel sets

    def prop_search(self, data, name, search_data, search_name, **_kwargs):
        assert name in data.bl_rna.properties and search_name in search_data.bl_rna.properties

    def label(self, text="", **_kwargs):
        self.labels.append(text)

    def template_list(self, list_type, _list_id, data, collection, active_data, active, **_kwargs):
        assert hasattr(bpy.types, list_type) and collection in data.bl_rna.properties
        assert active in active_data.bl_rna.properties

    def separator(self, **_kwargs):
        pass


def test_panel_draws():
    from moddm import panel
    obj = create_reference_armature(bpy.context)
    settings = settings_for(obj, "a person walks forward, then waves with the right hand", 6.0)
    generation.limits(MODEL_DIR)  # loaded, so the clause hint shows
    labels = []
    for cls in panel.classes[1:]:
        for mode in ('ACTIONS', 'FRAMES'):
            settings.gap_mode = mode
            drawn = SimpleNamespace(layout=Layout(labels))
            if hasattr(cls, "draw_header"):
                cls.draw_header(drawn, bpy.context)
            cls.draw(drawn, bpy.context)
    assert "1. a person walks forward (3.0 s)" in labels and "2. a person waves with the right hand (3.0 s)" in labels
    for label in ("Continue action", "Fill gap", "Regenerate frames", "No action on the rig"):
        assert label in labels, labels
    # Sidebar width (about 32 characters at the default size) for the texts that are not names.
    fixed = [t for t in labels if t and not t[0].isdigit()]
    assert max(len(t) for t in fixed) <= 28, fixed
    settings["seconds"] = 700.0  # as a file saved with another model may hold it (the field stops at the maximum)
    labels.clear()
    panel.MODDM_PT_generate.draw(SimpleNamespace(layout=Layout(labels)), bpy.context)
    assert "Model: 2-600 s" in labels, labels
    row = settings.segments.add()
    row.caption, row.seconds = "a person bows", 2.5
    panel.MODDM_UL_segments.draw_item(None, bpy.context, Layout(labels), settings, row, 0, settings, "segments_index")
    settings.use_segments = True
    panel.MODDM_PT_generate.draw(SimpleNamespace(layout=Layout(labels)), bpy.context)
    assert "1 segment, 2.5 s" in labels, labels


def expect_error(operator, words):
    actions = sorted(a.name for a in bpy.data.actions)
    try:
        operator()
    except RuntimeError as error:
        message = str(error)
    else:
        raise AssertionError("the operator succeeded on bad input")
    assert "Traceback" not in message and words.lower() in message.lower(), message
    assert sorted(a.name for a in bpy.data.actions) == actions
    print(f"  reported: {message.strip()}")


def test_bad_ranges():
    obj = create_reference_armature(bpy.context)
    settings = settings_for(obj)
    expect_error(bpy.ops.moddm.continue_action, "has no action")
    key(obj, fixture_features()[:100], "existing walk")
    settings.range_start, settings.range_end = 50, 140
    expect_error(bpy.ops.moddm.regenerate_range, "outside action 'existing walk' (frames 1-100)")
    settings.range_start, settings.range_end = 60, 50
    expect_error(bpy.ops.moddm.regenerate_range, "must come before")
    settings.range_start, settings.range_end = 3, 50
    expect_error(bpy.ops.moddm.regenerate_range, "shorter than one token")
    settings.range_start, settings.range_end = 20, 60
    settings.gap_mode, settings.seconds = 'FRAMES', 700.0
    expect_error(bpy.ops.moddm.fill_gap, "longer than the model's 600 s")
    settings.gap_mode = 'ACTIONS'
    expect_error(bpy.ops.moddm.fill_gap, "choose the action before the gap")


suite = Suite("test_editing")
for test in (test_readback_round_trip, test_readback_mixamo_rig):
    suite.run(test)
for test in (test_continue_reference_armature, test_continue_mixamo_rig, test_regenerate_range_keeps_outside_frames,
             test_fill_gap_between_actions, test_segments_and_long_durations, test_bad_ranges, test_panel_draws):
    if have_generator():
        suite.run(test)
    else:
        suite.skip(test, f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
preferences.model_dir = ""
suite.finish()
