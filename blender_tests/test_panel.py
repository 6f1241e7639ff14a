"""The panel and its operators under awkward use: limits checked before a job starts (as the command line words
them), undo while a generation runs, the reference armature placed clear of the scene, labels that fit the sidebar,
the empty prompt and the over-long prompt."""
import os
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bpy  # noqa: E402
import blf  # noqa: E402
from harness import MODEL_DIR, PREFERENCES as preferences, SOURCE_DIR, Suite, have_generator  # noqa: E402
from mathutils import Vector  # noqa: E402

from moddm import generation, job, panel  # noqa: E402
from moddm.armature import create_reference_armature  # noqa: E402

BUILD_DIR = os.environ.get("MODDM_BUILD_DIR") or os.path.join(SOURCE_DIR, "build")
CLI = os.path.join(BUILD_DIR, "native", "cli", "moddm")
SENTENCE_MODEL_DIR = os.path.join(SOURCE_DIR, "models", "v4")  # reads captions through the pretrained encoder


def settings_for(rig, prompt="a person walks forward", seconds=2.0, steps=2):
    settings = bpy.context.scene.moddm
    settings.target, settings.prompt, settings.seconds, settings.steps = rig, prompt, seconds, steps
    settings.variations, settings.use_segments, settings.model_guidance = 1, False, True
    return settings


def refusal(operator):
    """The operator's error report; it must fail and leave the file's actions as they were."""
    before = sorted(a.name for a in bpy.data.actions)
    try:
        operator()
    except RuntimeError as error:
        assert sorted(a.name for a in bpy.data.actions) == before
        return str(error)
    raise AssertionError("the operator succeeded")


def cli_error(*args):
    """What `moddm generate` says about the same request (its 'error: ...' line)."""
    result = subprocess.run([CLI, "generate", *args, "--model", MODEL_DIR, "--out",
                             os.path.join(tempfile.mkdtemp(), "x.bvh")], capture_output=True, text=True, timeout=300)
    assert result.returncode != 0, result.stderr
    return result.stderr.strip().splitlines()[-1].split("error: ", 1)[1]


def test_duration_field_from_model():
    limits = generation.limits(MODEL_DIR)
    rig = create_reference_armature(bpy.context)
    settings = settings_for(rig, seconds=9.8)  # the one-window length, stored as 9.800000190734863
    assert bpy.ops.moddm.generate() == {'FINISHED'}
    # The generation gave the fields the model's range (no literals).
    field = type(settings).bl_rna.properties["seconds"]
    assert field.hard_max == limits["max_seconds"] and field.soft_min == limits["min_seconds"], \
        (field.hard_max, field.soft_min)
    assert abs(field.hard_min - limits["frames_per_token"] / limits["fps"]) < 1e-6, field.hard_min
    assert type(settings).bl_rna.properties["steps"].hard_max == generation.generator(MODEL_DIR).info["steps"]
    settings.seconds = limits["max_seconds"] + 100.0
    assert settings.seconds == limits["max_seconds"]
    generation.Request("walk", settings.seconds).validate(limits)  # the field's own maximum is accepted


def test_limits_refused_before_start():
    steps = generation.generator(MODEL_DIR).info["steps"]  # the model's T
    settings = settings_for(create_reference_armature(bpy.context))
    # Steps over the model's T, as a file saved with another model may hold them (past the field's maximum).
    settings["steps"] = steps + 50
    message = refusal(bpy.ops.moddm.generate)
    print(f"  steps: {message}")
    assert "generation failed" not in message, "refused only once the job had started"
    assert cli_error("a person walks forward", "--steps", str(steps + 50)) in message
    settings.steps, settings.seconds = 2, 1.0
    message = refusal(bpy.ops.moddm.generate)
    print(f"  1 s: {message}")
    assert "generation failed" not in message
    assert cli_error("a person walks forward", "--seconds", "1") in message


def _wait(condition, seconds=120.0):
    deadline = time.perf_counter() + seconds
    while not condition():
        assert time.perf_counter() < deadline, "timed out"
        time.sleep(0.02)


def test_undo_cancels_running_job():
    rig = create_reference_armature(bpy.context)
    settings = settings_for(rig, seconds=9.8, steps=0)  # all of the model's steps: long enough to undo during
    request = generation.Request(settings.prompt, settings.seconds).validate(generation.limits(MODEL_DIR))
    actions = sorted(a.name for a in bpy.data.actions)
    bpy.ops.ed.undo_push(message="before generating")
    running = job.start(lambda progress: generation.generate(request, MODEL_DIR, progress), 1)
    try:
        _wait(lambda: running.done_steps > 0)
        assert settings.running and settings.progress >= 0.0
        status = settings.status
        print(f"  status: {status}")
        assert status.startswith("Generating") and status.count("%") == 1 and not re.search(r"\d+/\d+", status)
        bpy.ops.ed.undo_push(message="while generating")
        bpy.ops.ed.undo()
        settings = bpy.context.scene.moddm
        assert running.cancelled, "undo did not cancel the job"
        # The panel still shows the job until its worker has stopped and the operator took it; no second run.
        assert settings.running and settings.status == "Cancelling"
        message = refusal(bpy.ops.moddm.generate)
        assert "already running" in message, message
        _wait(lambda: running.outcome() is not None)
        kind, text = running.outcome()
        print(f"  outcome: {kind}: {text}")
        assert kind == 'cancelled' and "undo" in text
    finally:
        job.finish(running)
    assert not settings.running and settings.status == ""
    assert sorted(a.name for a in bpy.data.actions) == actions, "nothing is keyed"
    # A job whose worker finished before the undo keys nothing either.
    running = job.start(lambda progress: "a result", 1)
    try:
        _wait(lambda: not running.thread.is_alive())
        bpy.ops.ed.undo_push(message="finished")
        bpy.ops.ed.undo()
        assert running.outcome()[0] == 'cancelled'
    finally:
        job.finish(running)


def _box(objects):
    corners = [obj.matrix_world @ Vector(c) for obj in objects for c in obj.bound_box]
    return [min(c[i] for c in corners) for i in range(3)], [max(c[i] for c in corners) for i in range(3)]


def test_reference_armature_clear_of_scene():
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0.0, 0.0, 0.0))  # the default cube
    cube = bpy.context.active_object
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(2.2, 0.0, 1.0))  # where the first move would go
    sphere = bpy.context.active_object
    assert bpy.ops.moddm.create_reference_armature() == {'FINISHED'}
    bpy.context.view_layer.update()
    rig = bpy.context.scene.moddm.target
    assert rig is not None and rig.type == 'ARMATURE'
    assert bpy.context.view_layer.objects.active == rig and rig.select_get()
    assert not cube.select_get() and not sphere.select_get()
    assert tuple(cube.location) == (0.0, 0.0, 0.0), "the user's objects stay where they were"
    rig_box = _box([rig] + list(rig.children))
    assert abs(rig_box[0][2]) < 0.05, "the rig stands on the floor"
    for other in (cube, sphere):
        low, high = _box([other])
        assert not all(rig_box[0][i] < high[i] and low[i] < rig_box[1][i] for i in range(3)), \
            f"the rig stands inside {other.name}: {rig_box} vs {(low, high)}"


class Recorder:
    """Stands in for the UILayout, which headless Blender cannot draw: records what the panel draws and how."""

    def __init__(self, log, split=False):
        self.log, self.use_property_split, self.use_property_decorate = log, split, True
        self.enabled, self.scale_y, self.active = True, 1.0, True

    def _child(self, *_args, **_kwargs):
        return Recorder(self.log, self.use_property_split)

    column = row = box = split = _child

    def prop(self, data, name, text=None, **_kwargs):
        rna = data.bl_rna.properties[name]
        self.log.append(("prop", rna, rna.name if text is None else text, self.use_property_split))

    def prop_search(self, data, name, _search_data, _search_name, text=None, **_kwargs):
        self.prop(data, name, text, **_kwargs)

    def label(self, text="", **_kwargs):
        self.log.append(("label", None, text, False))

    def operator(self, idname, text=None, **_kwargs):
        self.log.append(("operator", None, text, False))
        return type("OperatorProperties", (), {})()  # what the panel sets the operator's options on

    def template_list(self, *_args, **_kwargs):
        pass


def test_labels_fit_sidebar():
    # Blender 3.4's default sidebar: 220 px (UI_SIDEBAR_PANEL_WIDTH) at UI scale 1, less the tab column and the
    # panel's margins; a property split gives its label 40% of that; text is drawn at 11 px with ~8 px padding.
    content = 220 - 26 - 2 * 8
    label_room, padding, checkbox = 0.4 * content - 8, 8, 20
    blf.size(0, 11)  # 3.4 took a dpi too, 72 by default; 4.0 dropped it
    rig = create_reference_armature(bpy.context)
    settings_for(rig)
    log = []
    job_running = job.start(lambda progress: time.sleep(0.5), 1)  # so the progress line is drawn too
    try:
        job_running.first_step = (time.perf_counter(), 0)
        job_running.done_steps, job_running.total_steps = 12, 50
        bpy.ops.moddm.bone_map(mode='EDIT')  # the bone map drawn with its fields
        for cls in (panel.MODDM_PT_generate, panel.MODDM_PT_segments, panel.MODDM_PT_edit, panel.MODDM_PT_rig):
            cls.draw(type("Panel", (), {"layout": Recorder(log)})(), bpy.context)
    finally:
        _wait(lambda: not job_running.thread.is_alive())
        job.finish(job_running)
    for kind, rna, text, split in log:
        if kind != "prop" or not text:
            continue
        width = blf.dimensions(0, text)[0]
        if rna.type == 'BOOLEAN':
            room = content - checkbox - padding
        elif rna.type in ('POINTER', 'ENUM', 'STRING'):  # a label beside the field
            room = label_room if split else content / 3 - padding
        else:  # numbers carry their label inside the field
            room = content - 2 * padding
        assert width <= room, f"'{text}' ({rna.identifier}) needs {width:.0f} px, has {room:.0f}"
    progress = [(rna, text) for kind, rna, text, _ in log if kind == "prop" and rna.identifier == "progress"]
    assert len(progress) == 1, progress
    rna, text = progress[0]
    # The bar shows the one percentage; its text says what runs and the time left, no raw fraction.
    assert rna.subtype == 'PERCENTAGE' and "%" not in text and not re.search(r"\d+/\d+|0\.\d", text), text
    print(f"  progress line: '{text}: {job_running.fraction:.0%}'")


def test_empty_prompt_unconditional():
    rig = create_reference_armature(bpy.context)
    settings_for(rig, prompt="   ")
    assert bpy.ops.moddm.generate() == {'FINISHED'}
    action = rig.animation_data.action
    assert action.name == "unconditional", action.name
    report = generation.word_report(MODEL_DIR)  # the operator's report ends with it
    assert "warning: the prompt is empty, so the motion is unconditional" in report, report
    # The command line does the same and says so.
    result = subprocess.run([CLI, "generate", "", "--seconds", "2", "--steps", "2", "--model", MODEL_DIR, "--out",
                             os.path.join(tempfile.mkdtemp(), "x.bvh")], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "prompt is empty" in result.stderr and "unconditional" in result.stderr, result.stderr


def test_long_prompt_reported():
    """A caption longer than the text encoder reads is reported: in words by a model with its own vocabulary (the
    default, v3), in word pieces by one that reads sentences (models/v4)."""
    rig = create_reference_armature(bpy.context)
    words = ("a person walks forward slowly while waving the right hand over the head and raising "
             "the left arm up high in the air like a tired old man on a long walk to the far end of the big "
             "room").split()
    try:
        for model_dir in (MODEL_DIR, SENTENCE_MODEL_DIR):
            preferences.model_dir = model_dir
            model = generation.generator(model_dir)
            max_words = model.info["limits"]["max_words"]
            prompt = words * 2 if model.info["reads_sentences"] else words  # 76 words: over 64 word pieces
            settings_for(rig, prompt=" ".join(prompt))
            assert bpy.ops.moddm.generate() == {'FINISHED'}
            report = generation.word_report(model_dir)
            print(f"  report: {report}")
            if model.info["reads_sentences"]:
                pieces = len(model.sentence_token_ids(" ".join(prompt)))
                assert pieces > max_words
                assert f"is {pieces} word pieces long and the text encoder reads {max_words}" in report, report
            else:
                assert len(words) > max_words
                assert f"has {len(words)} words and the text encoder reads {max_words}" in report, report
                assert "'to the far end of the big room' is ignored" in report, report
            settings_for(rig, prompt="a person walks forward")
            assert bpy.ops.moddm.generate() == {'FINISHED'}
            assert "text encoder reads" not in generation.word_report(model_dir)
    finally:
        preferences.model_dir = ""


def test_lengths_from_the_text():
    """The checkbox is drawn for a model that reads sentences, and the motion then lasts what its clauses ask (the
    clause hint says how long each is); a model with its own vocabulary neither draws it nor uses it."""
    rig = create_reference_armature(bpy.context)
    prompt = "a person jogs forward, then a woman waves at a friend"
    scene = bpy.context.scene
    try:
        for model_dir in (MODEL_DIR, SENTENCE_MODEL_DIR):
            preferences.model_dir = model_dir
            reads = generation.limits(model_dir)["reads_sentences"]  # loaded: the panel draws what it can do
            settings = settings_for(rig, prompt=prompt, seconds=8.0)
            settings.lengths_from_text = True
            log = []
            panel.MODDM_PT_generate.draw(type("Panel", (), {"layout": Recorder(log)})(), bpy.context)
            drawn = [rna.identifier for kind, rna, _, _ in log if kind == "prop"]
            assert ("lengths_from_text" in drawn) == reads, (model_dir, drawn)
            parts = generation.clauses(model_dir, prompt, "auto" if reads else 8.0)
            hints = [text for kind, _, text, _ in log if kind == "label" and text[:3] in ("1. ", "2. ")]
            assert hints == [f"{i}. {c} ({s:.1f} s)" for i, (c, s) in enumerate(parts, start=1)], (hints, parts)
            assert bpy.ops.moddm.generate() == {'FINISHED'}
            start, end = rig.animation_data.action.frame_range
            seconds = (end - start) / (scene.render.fps / scene.render.fps_base)
            expected = sum(s for _, s in parts) - 0.05  # keys span the frames between the first and the last
            assert abs(seconds - expected) < 0.1, (model_dir, seconds, parts)
            assert (abs(seconds - 7.95) < 0.1) != reads, (model_dir, seconds)
            print(f"  {os.path.basename(model_dir)}: {seconds:.2f} s {parts}")
    finally:
        preferences.model_dir = ""
        bpy.context.scene.moddm.lengths_from_text = False


suite = Suite("test_panel")
suite.run(test_labels_fit_sidebar)
suite.run(test_reference_armature_clear_of_scene)
for test in (test_limits_refused_before_start, test_duration_field_from_model, test_undo_cancels_running_job,
             test_empty_prompt_unconditional, test_long_prompt_reported, test_lengths_from_the_text):
    if not have_generator():
        suite.skip(test, f"needs _moddm.Generator and a trained model in {MODEL_DIR} (or MODDM_MODEL_DIR)")
    elif test in (test_limits_refused_before_start, test_empty_prompt_unconditional) and not os.path.isfile(CLI):
        suite.skip(test, f"needs the command line tool at {CLI} (cmake --build build --target moddm)")
    else:
        suite.run(test)
suite.finish()
