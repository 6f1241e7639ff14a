"""Thin operators: gather settings, call generation/armature functions, report."""
import threading
import time

import bpy

from . import generation, keying, native, preferences
from .armature import create_reference_armature
from .native import ModdmError
from .retarget import RigBinding


def _target(context, settings):
    obj = settings.target or context.active_object
    if obj is None:
        raise ModdmError("no target: pick an armature in the moddm panel or create the reference armature")
    return RigBinding(obj, settings.rig_preset)


def _request(settings):
    guidance = None if settings.model_guidance else settings.guidance
    return generation.Request(settings.prompt, settings.seconds, settings.variations, guidance,
                              settings.steps, settings.seed).validate()


def _key_all(context, binding, request, motions, foot_contacts, match_scene_fps):
    actions = [generation.apply_features(context.scene, binding, features,
                                         generation.action_name(request.prompt, i, len(motions)),
                                         foot_contacts, match_scene_fps)
               for i, features in enumerate(motions)]
    # Each variation assigned in turn; the first one stays on the rig, the rest are kept by fake users.
    binding.object.animation_data.action = actions[0]
    if keying.SLOTTED_ACTIONS:
        binding.object.animation_data.action_slot = actions[0].slots[0]
    return actions


class GenerationJob:
    """Runs the native generation on a worker thread; touches no bpy data."""

    def __init__(self, request, model_dir):
        self.request, self.model_dir = request, model_dir
        self.done_steps, self.total_steps = 0, request.steps
        self.cancelled = False
        self.result, self.error = None, None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _progress(self, done, total):
        self.done_steps, self.total_steps = done, total
        return not self.cancelled

    def _run(self):
        try:
            self.result = generation.generate(self.request, self.model_dir, self._progress)
        except ModdmError as error:
            self.error = str(error)


class MODDM_OT_generate(bpy.types.Operator):
    """Generate motion from the prompt and key it onto the target armature as a new action"""
    bl_idname = "moddm.generate"
    bl_label = "Generate"
    bl_options = {'REGISTER', 'UNDO'}

    def _prepare(self, context):
        settings = context.scene.moddm
        request = _request(settings)
        binding = _target(context, settings)
        model_dir = generation.resolve_model_dir(preferences.model_dir(context))
        native.require("Generator")
        return settings, request, binding, model_dir

    def execute(self, context):
        """Synchronous (scripts, background mode): progress printed to the console."""
        try:
            settings, request, binding, model_dir = self._prepare(context)
            started = time.perf_counter()

            def progress(done, total):
                print(f"moddm: step {done}/{total}", flush=True)
                return True
            motions = generation.generate(request, model_dir, progress)
            actions = _key_all(context, binding, request, motions, settings.foot_contacts, settings.match_scene_fps)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, "; ".join(filter(None, (
            f"{len(actions)} action(s) '{actions[0].name}' in {time.perf_counter() - started:.1f} s",
            binding.report(), generation.word_report(model_dir)))))
        return {'FINISHED'}

    def invoke(self, context, _event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._settings, request, _, model_dir = self._prepare(context)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        if self._settings.running:
            self.report({'WARNING'}, "a generation is already running")
            return {'CANCELLED'}
        self._job = GenerationJob(request, model_dir)
        self._settings.running, self._settings.progress, self._settings.status = True, 0.0, "loading model"
        self._job.thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _finish(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        self._settings.running = False
        self._settings.status = ""
        for area in context.screen.areas:
            area.tag_redraw()

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and not job.cancelled:
            job.cancelled = True
            self._settings.status = "cancelling"
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        fraction = job.done_steps / max(job.total_steps, 1)
        self._settings.progress = fraction
        if job.done_steps:
            self._settings.status = f"step {job.done_steps}/{job.total_steps}"
        context.window_manager.progress_update(int(fraction * 100))
        context.workspace.status_text_set(f"moddm: {self._settings.status} ({fraction:.0%}), Esc cancels")
        for area in context.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()
        if job.thread.is_alive():
            return {'RUNNING_MODAL'}
        self._finish(context)
        if job.error is not None:
            self.report({'WARNING'} if job.cancelled else {'ERROR'}, job.error)
            return {'CANCELLED'}
        try:
            binding = _target(context, self._settings)  # bound again: the rig may have changed meanwhile
            actions = _key_all(context, binding, job.request, job.result,
                               self._settings.foot_contacts, self._settings.match_scene_fps)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({'INFO'}, "; ".join(filter(None, (f"{len(actions)} action(s) '{actions[0].name}'", binding.report(),
                                                       generation.word_report(job.model_dir)))))
        return {'FINISHED'}


class MODDM_OT_create_reference_armature(bpy.types.Operator):
    """Add the 22-joint reference armature with a skinned mannequin and make it the target"""
    bl_idname = "moddm.create_reference_armature"
    bl_label = "Create reference armature"
    bl_options = {'REGISTER', 'UNDO'}

    mannequin: bpy.props.BoolProperty(name="Mannequin", default=True, description="Add a skinned mesh")

    def execute(self, context):
        if context.mode != 'OBJECT':
            self.report({'ERROR'}, "switch to Object Mode first")
            return {'CANCELLED'}
        try:
            obj = create_reference_armature(context, mannequin=self.mannequin)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        context.scene.moddm.target = obj
        self.report({'INFO'}, f"created '{obj.name}'")
        return {'FINISHED'}


classes = (MODDM_OT_generate, MODDM_OT_create_reference_armature)
