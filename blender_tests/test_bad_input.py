"""Bad input to the operators gives a report (not a traceback) and changes nothing; the rig's action stays."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
from harness import Suite, fixture_features  # noqa: E402

from moddm import generation  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402
from moddm.native import ModdmError  # noqa: E402
from moddm.retarget import RigBinding  # noqa: E402

preferences = bpy.context.preferences.addons["moddm"].preferences


def state():
    objects = sorted(o.name for o in bpy.data.objects)
    actions = sorted((a.name, len(a.fcurves)) for a in bpy.data.actions)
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


def test_empty_prompt():
    keyed_rig()
    bpy.context.scene.moddm.prompt = "   "
    expect_report(bpy.ops.moddm.generate, "prompt is empty")
    # Invoked as from the panel's button (in background mode it runs synchronously).
    expect_report(lambda: bpy.ops.moddm.generate('INVOKE_DEFAULT'), "prompt is empty")


def test_zero_duration():
    keyed_rig()
    bpy.context.scene.moddm.seconds = 0.0
    expect_report(bpy.ops.moddm.generate, "duration must be positive")


def test_too_long_duration():
    keyed_rig()
    bpy.context.scene.moddm.seconds = 60.0
    expect_report(bpy.ops.moddm.generate, "longer than the model")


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
    expect_report(bpy.ops.moddm.generate, "no bone for the pelvis")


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
for test in (test_empty_prompt, test_zero_duration, test_too_long_duration, test_non_armature_target, test_no_model,
             test_rig_without_pelvis, test_missing_module, test_bad_request_values):
    suite.run(test)
suite.finish()
