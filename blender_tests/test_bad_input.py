"""Bad input to the operators gives a report (not a traceback) and changes nothing; the rig's action stays."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
from harness import MODEL_DIR, PREFERENCES as preferences, Suite, compat, fixture_features, have_generator  # noqa: E402

from moddm import generation  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402
from moddm.native import ModdmError  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402


def state():
    objects = sorted(o.name for o in bpy.data.objects)
    actions = sorted((a.name, len(compat.action_fcurves(a))) for a in bpy.data.actions)
    assigned = {o.name: o.animation_data.action.name for o in bpy.data.objects
                if o.animation_data and o.animation_data.action}
    return objects, actions, assigned


def expect_report(operator, words, **kwargs):
    """Run the operator; it must fail with an error report containing `words` and leave the file as it was."""
    before = state()
    try:
        operator(**kwargs)
    except RuntimeError as error:
        message = str(error)
    else:
        raise AssertionError("the operator succeeded on bad input")
    assert "Traceback" not in message, message
    assert words.lower() in message.lower(), message
    assert state() == before, (before, state())
    print(f"  reported: {message.strip()}")


def keyed_rig():
    obj = create_reference_armature(bpy.context)
    generation.apply_features(bpy.context.scene, RigBinding(obj), fixture_features(), "existing", False)
    settings = bpy.context.scene.moddm
    settings.target = obj
    settings.prompt = "a person jumps"
    settings.seconds = 3.0
    return obj


def test_zero_duration():
    keyed_rig()
    settings = bpy.context.scene.moddm
    row = settings.segments.add()
    row.caption, row.seconds = "a person walks", 0.0
    try:
        expect_report(bpy.ops.moddm.generate, "needs a positive duration")
        # Invoked as from the panel's button (in background mode it runs synchronously).
        expect_report(lambda: bpy.ops.moddm.generate('INVOKE_DEFAULT'), "needs a positive duration")
    finally:
        settings.segments.clear()


def test_too_long_duration():
    keyed_rig()
    # Over the model's whole-timeline limit (info['limits']), as a file saved with another model may hold it (the
    # field itself stops at the model's maximum).
    bpy.context.scene.moddm["seconds"] = 700.0
    expect_report(bpy.ops.moddm.generate, "longer than the model's 600 s")


def test_too_short_duration():
    keyed_rig()
    bpy.context.scene.moddm.seconds = 1.0
    expect_report(bpy.ops.moddm.generate, f"shorter than the {generation.limits(MODEL_DIR)['min_tokens']} this model")


def test_limits_from_model():
    limits = generation.limits(MODEL_DIR)
    # Durations over one 9.8 s sampling window are valid (the timeline is sampled in windows); a float
    # property's 9.8 (9.800000190734863) and the limits themselves pass.
    for seconds in (limits["window_seconds"] + 5.0, 9.800000190734863, limits["max_seconds"], limits["min_seconds"]):
        generation.Request("walk", seconds).validate(limits)
    # Counted in whole tokens: one token short of the shortest motion is refused.
    token = limits["frames_per_token"] / limits["fps"]
    for seconds, words in ((limits["max_seconds"] + 1.0, "longer"), (limits["min_seconds"] - token, "shorter")):
        try:
            generation.Request("walk", seconds).validate(limits)
        except ModdmError as error:
            assert words in str(error), error
        else:
            raise AssertionError(f"{seconds} s accepted")
    # Around given motion the new part may be short, but the whole timeline still has its limit.
    generation.Request("walk", 0.4).validate(limits, context_seconds=5.0)
    try:
        generation.Request("walk", 10.0).validate(limits, context_seconds=limits["max_seconds"])
    except ModdmError as error:
        assert "with the motion around it" in str(error), error
    else:
        raise AssertionError("an over-long timeline accepted")
    try:
        generation.Request("", segments=[("walk", 2.0), ("  ", 1.0)]).validate(limits)
    except ModdmError as error:
        assert "segment 2 has no caption" in str(error), error
    else:
        raise AssertionError("an empty segment accepted")


def test_non_armature_target():
    keyed_rig()
    bpy.context.scene.moddm.target = None
    bpy.ops.mesh.primitive_cube_add()
    expect_report(bpy.ops.moddm.generate, "select an armature")


def test_no_model():
    keyed_rig()
    preferences.model_dir = "/nonexistent/moddm/model"
    try:
        expect_report(bpy.ops.moddm.generate, "no model directory at '/nonexistent/moddm/model'")
    finally:
        preferences.model_dir = ""


def test_rig_without_pelvis():
    obj = keyed_rig()
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    obj.data.edit_bones["pelvis"].name = "not_a_known_name"
    bpy.ops.object.mode_set(mode='OBJECT')
    bpy.context.scene.moddm.rig_preset = 'REFERENCE'
    try:
        expect_report(bpy.ops.moddm.generate, "no bone for the pelvis")
    finally:
        bpy.context.scene.moddm.rig_preset = 'AUTO'
    # Auto maps the renamed bone by the rig's shape (the hips bone with both legs and the spine).
    from moddm.retarget import RigBinding
    binding = RigBinding(obj, 'AUTO')
    assert binding.preset == 'SHAPE' and binding.mapping[0] == "not_a_known_name" and not binding.unmapped


def test_missing_module():
    keyed_rig()
    package = sys.modules["moddm"]
    saved = package.__dict__.pop("_moddm"), sys.modules["moddm._moddm"]
    sys.modules["moddm._moddm"] = None  # what a missing or unloadable .so looks like to `from . import _moddm`
    try:
        expect_report(bpy.ops.moddm.generate, "compiled module _moddm could not be loaded")
        expect_report(bpy.ops.moddm.create_reference_armature, "compiled module _moddm could not be loaded")
    finally:
        package._moddm, sys.modules["moddm._moddm"] = saved


def test_bad_request_values():
    for request, words in ((generation.Request("walk", variations=0), "variation"),
                           (generation.Request("walk", steps=0), "step"),
                           (generation.Request("walk", guidance=-1), "guidance")):
        try:
            request.validate()
        except ModdmError as error:
            assert words in str(error), error
        else:
            raise AssertionError(f"{request} accepted")


suite = Suite("test_bad_input")
for test in (test_zero_duration, test_non_armature_target, test_no_model,
             test_rig_without_pelvis, test_missing_module, test_bad_request_values):
    suite.run(test)
for test in (test_too_long_duration, test_too_short_duration, test_limits_from_model):
    if have_generator():
        suite.run(test)
    else:
        suite.skip(test, f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
suite.finish()
