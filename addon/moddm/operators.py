"""Thin operators: gather settings, call generation/armature functions, report."""
import json
import os
import time

import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper
from mathutils import Vector

from . import editing, generation, job, keying, native, preferences, properties, readback
from .armature import create_reference_armature
from .compat import assign_action, import_gltf
from .native import ModdmError
from .retarget import RigBinding, find_mapping, presets, read_preset, vrm_overrides
from .vrm import VrmError, read_humanoid


def panel_preset(settings):
    """The panel's 'Rig preset' choice: a preset id, or the user's file read and validated."""
    return read_preset(bpy.path.abspath(settings.user_preset)) if settings.rig_preset == 'USER' else settings.rig_preset


def overrides(obj):
    """{joint name: bone name} the user chose in the panel's bone map of obj."""
    return {item.joint: item.bone for item in obj.moddm_bones if item.bone}


def binding_for(obj, settings, preset=None):
    """obj bound with the panel's preset (or `preset`) and the user's bone choices on it."""
    chosen = overrides(obj) if obj is not None and obj.type == 'ARMATURE' else None
    return RigBinding(obj, panel_preset(settings) if preset is None else preset, chosen)


def _target(context, settings):
    obj = settings.target or context.active_object
    if obj is None:
        raise ModdmError("no target: pick an armature in the moddm panel or create the reference armature")
    return binding_for(obj, settings)


def _segments(settings):
    """The panel's segment rows as [(caption, seconds)], or None when the list is off or empty."""
    if not settings.use_segments or not len(settings.segments):
        return None
    return [(row.caption, row.seconds) for row in settings.segments]


def _request(settings, limits=None, context_seconds=0.0, seconds=None):
    """The panel's request; `seconds` given (the new part of an edit) is its length whatever the settings say."""
    guidance = None if settings.model_guidance else settings.guidance
    segments = _segments(settings)
    from_text = seconds is None and segments is None and generation.lengths_from_text(settings.lengths_from_text, limits)
    seconds = settings.seconds if seconds is None else seconds
    return generation.Request(settings.prompt, seconds, settings.variations, guidance,
                              settings.steps or None, settings.seed, segments=segments,
                              lengths_from_text=from_text).validate(limits, context_seconds)


def _key_all(context, binding, request, motions, foot_contacts, match_scene_fps):
    actions = [generation.apply_features(context.scene, binding, features,
                                         generation.action_name(request.label, i, len(motions)),
                                         foot_contacts, match_scene_fps)
               for i, features in enumerate(motions)]
    return _assign_first(binding, actions)


def _assign_first(binding, actions):
    # Each variation assigned in turn; the first one stays on the rig, the rest are kept by fake users.
    assign_action(binding.object.animation_data, actions[0])
    return actions


class _BackgroundGeneration:
    """What the generating operators share: run synchronously from scripts and in background mode (progress
    printed), or as a modal job (job.py) with progress in the status bar and the panel, Esc or undo to cancel,
    one undo step.
    Subclasses give _prepare(context) -> (work(progress) -> result, total steps, state) with every bpy read done
    there, and _apply(context, result, state) -> report text, which keys the result."""
    bl_options = {'REGISTER', 'UNDO'}

    def _prepare(self, context):
        raise NotImplementedError

    def _apply(self, context, result, state):
        raise NotImplementedError

    def execute(self, context):
        """Synchronous (scripts, background mode): progress printed to the console."""
        started = time.perf_counter()
        try:
            job.refuse_while_running()
            work, _, state = self._prepare(context)

            def progress(done, total):
                print(f"moddm: step {done}/{total}", flush=True)
                return True
            report = self._apply(context, work(progress), state)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({generation.report_level(report)}, f"{report} ({time.perf_counter() - started:.1f} s)")
        return {'FINISHED'}

    def invoke(self, context, _event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            job.refuse_while_running()
            work, total, self._state = self._prepare(context)  # every limit checked before the job starts
            self._job = job.start(work, total)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _finish(self, context):
        job.finish(self._job)
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        for area in context.screen.areas:
            area.tag_redraw()

    def cancel(self, context):
        """The modal handler is removed without finishing (a file loaded, the window closed)."""
        self._job.cancel("the generation's window went away")
        self._finish(context)

    def modal(self, context, event):
        running = self._job
        if event.type == 'ESC' and event.value == 'PRESS':
            running.cancel("Esc")
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        context.window_manager.progress_update(int(running.fraction * 100))
        context.workspace.status_text_set(f"moddm: {running.status()}; Esc cancels")
        for area in context.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()
        outcome = running.outcome()
        if outcome is None:
            return {'RUNNING_MODAL'}
        self._finish(context)
        kind, value = outcome
        if kind != 'done':
            self.report({'WARNING'} if kind == 'cancelled' else {'ERROR'}, value)
            return {'CANCELLED'}
        try:
            report = self._apply(context, value, self._state)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        self.report({generation.report_level(report)}, report)
        return {'FINISHED'}


def _model_dir(context):
    """The model, loaded (waiting for the panel's preload if it is under way), with its limits on the fields."""
    model_dir = generation.resolve_model_dir(preferences.model_dir(context))
    native.require("Generator")
    properties.use_model_limits(generation.limits(model_dir))
    return model_dir


class MODDM_OT_generate(_BackgroundGeneration, bpy.types.Operator):
    """Generate motion from the prompt and key it onto the target armature as a new action"""
    bl_idname = "moddm.generate"
    bl_label = "Generate"

    def _prepare(self, context):
        settings = context.scene.moddm
        _request(settings)  # the prompt and values checked before the model loads
        binding = _target(context, settings)
        model_dir = _model_dir(context)
        request = _request(settings, generation.limits(model_dir))
        return (lambda progress: generation.generate(request, model_dir, progress)), request.steps or 1, \
            (request, model_dir)

    def _apply(self, context, motions, state):
        request, model_dir = state
        settings = context.scene.moddm
        binding = _target(context, settings)  # bound again: the rig may have changed meanwhile
        actions = _key_all(context, binding, request, motions, settings.foot_contacts, settings.match_scene_fps)
        return "; ".join(filter(None, (f"{len(actions)} action(s) '{actions[0].name}'", binding.report(),
                                       generation.word_report(model_dir))))


class _EditOperator(_BackgroundGeneration):
    """An edit of the motion on the target rig: the real motion is read back, the new part generated around it,
    and the spliced whole keyed as a new action from the original's first frame; the rig's actions are kept."""
    suffix = ""
    uses_duration = True  # False: the new part's length comes from the edit (a frame range)

    def _edit(self, context, settings, binding, seconds):
        """The editing.Edit to generate (reads the rig; raises ModdmError)."""
        raise NotImplementedError

    def _prepare(self, context):
        settings = context.scene.moddm
        # The prompt and values checked before anything is read or loaded.
        request = _request(settings, seconds=None if self.uses_duration else 1.0)
        binding = _target(context, settings)
        edit = self._edit(context, settings, binding, request.total_seconds)
        model_dir = _model_dir(context)
        request = _request(settings, generation.limits(model_dir), edit.context_seconds, edit.seconds)
        state = (request, model_dir, edit, binding.object.name)
        return (lambda progress: editing.run(edit, request, model_dir, progress)), request.steps or 1, state

    def _apply(self, context, result, state):
        request, model_dir, edit, rig_name = state
        settings = context.scene.moddm
        obj = bpy.data.objects.get(rig_name)
        if obj is None:
            raise ModdmError(f"armature '{rig_name}' was removed while generating")
        binding = binding_for(obj, settings)
        features, plan = result
        label = " ".join(request.label.split())[:60 - len(self.suffix)]
        actions = []
        for i, motion in enumerate(features):
            joints = editing.splice(edit, motion, plan, binding.skeleton, settings.foot_contacts)
            name = generation.action_name(f"{label} {self.suffix}", i, len(features))
            actions.append(keying.key_joints(context.scene, binding, joints, name, binding.skeleton.fps,
                                             frame_start=edit.first_frame, match_scene_fps=settings.match_scene_fps))
        _assign_first(binding, actions)
        begin, end = plan["new_frames"]
        return "; ".join(filter(None, (
            f"{len(actions)} action(s) '{actions[0].name}': {end - begin} new frames after {begin} kept",
            binding.report(), generation.word_report(model_dir))))


def _scene_to_motion(motion, frame):
    """Index in a read-back motion (20 fps) of a scene frame."""
    return int(round((frame - motion.first_frame) * motion.fps / motion.scene_fps))


def _check_frames(action, first, last, strict):
    lo, hi = readback.action_frames(action)
    if first > last or (strict and first == last):
        raise ModdmError(f"frames {first}-{last}: the first frame must come before the last")
    if first < lo or last > hi:
        raise ModdmError(f"frames {first}-{last} are outside action '{action.name}' (frames {lo}-{hi})")


class MODDM_OT_continue_action(_EditOperator, bpy.types.Operator):
    """Continue the target rig's current action with the prompt for the panel's duration, as a new action"""
    bl_idname = "moddm.continue_action"
    bl_label = "Continue action"
    suffix = "(continued)"

    def _edit(self, context, settings, binding, seconds):
        action = readback.current_action(binding.object)
        motion = readback.read_action(context.scene, binding, action)
        before = editing.check_part(motion.joints, f"action '{action.name}'")
        if before is None:
            raise ModdmError(f"action '{action.name}' has no frames to continue")
        return editing.Edit(before, None, seconds, motion.first_frame, action.name)


class MODDM_OT_fill_gap(_EditOperator, bpy.types.Operator):
    """Generate the prompt's motion for the panel's duration between two actions (or between two frames of the
    current action), as a new action holding both sides"""
    bl_idname = "moddm.fill_gap"
    bl_label = "Fill gap"
    suffix = "(in-between)"

    def _edit(self, context, settings, binding, seconds):
        scene = context.scene
        if settings.gap_mode == 'ACTIONS':
            first, second = settings.gap_from, settings.gap_to
            if first is None or second is None:
                raise ModdmError("choose the action before the gap and the action after it in the panel")
            a = readback.read_action(scene, binding, first)
            b = readback.read_action(scene, binding, second)
            before = editing.check_part(a.joints, f"action '{first.name}'")
            after = editing.check_part(b.joints, f"action '{second.name}'")
            if before is None or after is None:
                raise ModdmError(f"actions '{first.name}' and '{second.name}' both need frames")
            return editing.Edit(before, after, seconds, a.first_frame, first.name)
        action = readback.current_action(binding.object)
        _check_frames(action, settings.range_start, settings.range_end, strict=True)
        motion = readback.read_action(scene, binding, action)
        cut_a = _scene_to_motion(motion, settings.range_start) + 1
        cut_b = min(_scene_to_motion(motion, settings.range_end), len(motion.joints) - 1)
        before = editing.check_part(motion.joints[:cut_a], f"the part up to frame {settings.range_start}")
        after = editing.check_part(motion.joints[cut_b:], f"the part from frame {settings.range_end}")
        return editing.Edit(before, after, seconds, motion.first_frame, action.name)


class MODDM_OT_regenerate_range(_EditOperator, bpy.types.Operator):
    """Regenerate frames From..To of the current action from the prompt, keeping the frames outside them, as a
    new action"""
    bl_idname = "moddm.regenerate_range"
    bl_label = "Regenerate frames"
    suffix = "(regenerated)"
    uses_duration = False

    def _edit(self, context, settings, binding, seconds):
        action = readback.current_action(binding.object)
        _check_frames(action, settings.range_start, settings.range_end, strict=False)
        motion = readback.read_action(context.scene, binding, action)
        first = _scene_to_motion(motion, settings.range_start)
        last = min(_scene_to_motion(motion, settings.range_end), len(motion.joints) - 1)
        before = editing.check_part(motion.joints[:first], f"the part before frame {settings.range_start}")
        after = editing.check_part(motion.joints[last + 1:], f"the part after frame {settings.range_end}")
        frames = last - first + 1
        return editing.Edit(before, after, frames / motion.fps, motion.first_frame, action.name, new_frames=frames)


class MODDM_OT_segment_add(bpy.types.Operator):
    """Add a segment (caption and seconds) after the selected one"""
    bl_idname = "moddm.segment_add"
    bl_label = "Add segment"
    bl_options = {'REGISTER', 'UNDO', 'INTERNAL'}

    def execute(self, context):
        settings = context.scene.moddm
        row = settings.segments.add()
        row.caption, row.seconds = (settings.prompt if not len(settings.segments) > 1 else ""), 3.0
        index = min(settings.segments_index + 1, len(settings.segments) - 1) if len(settings.segments) > 1 else 0
        settings.segments.move(len(settings.segments) - 1, index)
        settings.segments_index = index
        settings.use_segments = True
        return {'FINISHED'}


class MODDM_OT_segment_remove(bpy.types.Operator):
    """Remove the selected segment"""
    bl_idname = "moddm.segment_remove"
    bl_label = "Remove segment"
    bl_options = {'REGISTER', 'UNDO', 'INTERNAL'}

    @classmethod
    def poll(cls, context):
        return len(context.scene.moddm.segments) > 0

    def execute(self, context):
        settings = context.scene.moddm
        settings.segments.remove(settings.segments_index)
        settings.segments_index = max(0, min(settings.segments_index, len(settings.segments) - 1))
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
        others = [o for o in context.view_layer.objects if o.visible_get()]
        try:
            obj = create_reference_armature(context, mannequin=self.mannequin)
        except ModdmError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        context.view_layer.update()  # the new objects' bounding boxes
        _place_clear_of(obj, others)
        for other in context.view_layer.objects.selected:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        context.scene.moddm.target = obj
        if context.area is not None and context.area.type == 'VIEW_3D':
            with context.temp_override(area=context.area, region=_window_region(context.area)):
                bpy.ops.view3d.view_selected()
        self.report({'INFO'}, f"created '{obj.name}'")
        return {'FINISHED'}


def _report_errors(operator, run):
    try:
        message = run()
    except ModdmError as error:
        operator.report({'ERROR'}, str(error))
        return {'CANCELLED'}
    operator.report({'INFO'}, message)
    return {'FINISHED'}


def _target_armature(context):
    obj = context.scene.moddm.target or context.active_object
    if obj is None or obj.type != 'ARMATURE':
        raise ModdmError("pick the target armature in the moddm panel (or select one)")
    return obj


class MODDM_OT_retarget_action(bpy.types.Operator):
    """Put the 'From' rig's current action onto the target rig as a new action, over the same frames; the source
    rig and its action are not changed"""
    bl_idname = "moddm.retarget_action"
    bl_label = "Retarget action"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        def run():
            settings = context.scene.moddm
            target = _target_armature(context)
            source = settings.retarget_source
            if source is None or source is target:
                raise ModdmError("pick the rig to copy from under 'From' (another armature with an action)")
            readback.current_action(source)
            # The source maps by its own names (or its bone map); the panel's preset is the target's.
            target_binding = binding_for(target, settings)
            action = readback.retarget(context.scene, binding_for(source, settings, 'AUTO'), target_binding)
            return f"action '{action.name}' on '{target.name}'; {target_binding.report()}"
        return _report_errors(self, run)


class MODDM_OT_bone_map(bpy.types.Operator):
    """Edit: list the target rig's joints so each can be given another bone (kept on the rig); Clear: forget the
    bones chosen by hand, so the preset maps the rig again"""
    bl_idname = "moddm.bone_map"
    bl_label = "Bone map"
    bl_options = {'REGISTER', 'UNDO'}

    mode: bpy.props.EnumProperty(items=(('EDIT', "Edit bone map", "Pick a bone for any joint"),
                                        ('CLEAR', "Clear bone map", "Forget the bones chosen by hand")))

    def execute(self, context):
        def run():
            obj = _target_armature(context)
            chosen = overrides(obj)
            obj.moddm_bones.clear()
            if self.mode == 'CLEAR':
                return f"bone map of '{obj.name}' cleared"
            for joint in native.Skeleton().joint_names:
                item = obj.moddm_bones.add()
                item.joint, item.bone = joint, chosen.get(joint, "")
            return f"bone map of '{obj.name}': pick a bone for any joint to override the preset"
        return _report_errors(self, run)


def _humanoid(path):
    try:
        return read_humanoid(path)
    except VrmError as error:
        raise ModdmError(str(error)) from None


def map_from_vrm(obj, path, humanoid=None):
    """obj's bone map from the humanoid table of the VRM file it was imported from; the user's bones for joints
    the table lacks stay. Returns the report: joints mapped, and why any are not."""
    humanoid = _humanoid(path) if humanoid is None else humanoid
    skeleton = native.Skeleton()
    chosen, missing = vrm_overrides(humanoid, obj.data.bones.keys(), skeleton)
    if not chosen:
        raise ModdmError(f"VRM file '{path}': none of its humanoid nodes is a bone of '{obj.name}'; pick the file "
                         "this avatar was imported from")
    kept = overrides(obj)
    obj.moddm_bones.clear()
    for joint in skeleton.joint_names:
        item = obj.moddm_bones.add()
        item.joint, item.bone = joint, chosen.get(joint, kept.get(joint, ""))
    text = f"bone map of '{obj.name}' from '{os.path.basename(path)}': {len(chosen)}/{skeleton.count} joints mapped"
    return text + (f"; missing: {', '.join(missing)}" if missing else "")


class _VrmFile(ImportHelper):
    """A .vrm chosen in the file browser."""
    bl_options = {'REGISTER', 'UNDO'}
    filename_ext = ".vrm"
    filter_glob: bpy.props.StringProperty(default="*.vrm", options={'HIDDEN'})


class MODDM_OT_vrm_bone_map(bpy.types.Operator, _VrmFile):
    """Map the target rig from the humanoid bone table of the VRM file it was imported from (its bone names may
    be anything)"""
    bl_idname = "moddm.vrm_bone_map"
    bl_label = "VRM file..."

    def execute(self, context):
        return _report_errors(self, lambda: map_from_vrm(_target_armature(context), self.filepath))


class MODDM_OT_import_vrm(bpy.types.Operator, _VrmFile):
    """Import a VRM avatar with Blender's glTF importer, make it the target and map its bones from the file's
    humanoid table"""
    bl_idname = "moddm.import_vrm"
    bl_label = "Import VRM avatar"

    def execute(self, context):
        def run():
            humanoid = _humanoid(self.filepath)  # a file that is no VRM is refused before anything is imported
            before = set(bpy.data.objects)
            if import_gltf(self.filepath) != {'FINISHED'}:
                raise ModdmError(f"Blender's glTF importer could not import '{self.filepath}'")
            armatures = [obj for obj in bpy.data.objects if obj not in before and obj.type == 'ARMATURE']
            if not armatures:
                raise ModdmError(f"VRM file '{self.filepath}' imported no armature")
            context.scene.moddm.target = armatures[0]
            return map_from_vrm(armatures[0], self.filepath, humanoid)
        return _report_errors(self, run)


def preset_json(binding, label):
    """The bound rig's joint -> bone map as a preset (the schema of native/data/presets), with the followers and
    properties of the preset it started from."""
    base = presets().get(binding.preset, {})
    spec = {"label": label, "description": f"Bone map of '{binding.object.name}', saved from the moddm panel",
            "joints": {binding.skeleton.joint_names[j]: {"joints": [bone]} for j, bone in sorted(binding.mapping.items())}}
    for key in ("followers", "properties"):
        if base.get(key):
            spec[key] = base[key]
    return spec


class MODDM_OT_save_rig_preset(bpy.types.Operator, ExportHelper):
    """Save the target rig's bone map (the preset's choices with yours) as a preset file, and use it"""
    bl_idname = "moddm.save_rig_preset"
    bl_label = "Save as preset"
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    def execute(self, context):
        def run():
            settings = context.scene.moddm
            binding = binding_for(_target_armature(context), settings)
            text = json.dumps(preset_json(binding, bpy.path.display_name_from_filepath(self.filepath)), indent=2)
            with open(self.filepath, "w", encoding="utf-8") as f:
                f.write(text + "\n")
            read_preset(self.filepath)  # what the panel will read back
            settings.user_preset, settings.rig_preset = self.filepath, 'USER'
            return f"saved {len(binding.mapping)} joints to {self.filepath}; 'Rig preset' now uses it"
        return _report_errors(self, run)


class MODDM_OT_check_rig_preset(bpy.types.Operator):
    """Read the chosen preset file and say whether it is valid and what it maps on the target rig"""
    bl_idname = "moddm.check_rig_preset"
    bl_label = "Check preset file"

    def execute(self, context):
        def run():
            settings = context.scene.moddm
            preset = read_preset(bpy.path.abspath(settings.user_preset))
            obj = settings.target or context.active_object
            if obj is None or obj.type != 'ARMATURE':
                return f"preset '{preset['label']}' is valid ({len(preset['joints'])} joints named)"
            mapping, _, unmapped = find_mapping(obj.data.bones.keys(), preset, native.Skeleton())
            return (f"preset '{preset['label']}' is valid: {len(mapping)} joints found on '{obj.name}'" +
                    (f"; not found: {', '.join(unmapped)}" if unmapped else ""))
        return _report_errors(self, run)


_NO_VOLUME = {'CAMERA', 'LIGHT', 'EMPTY', 'SPEAKER', 'LIGHT_PROBE'}


def _world_box(objects):
    """(min, max) corners of the objects' world-space bounding boxes together."""
    corners = [obj.matrix_world @ Vector(corner) for obj in objects for corner in obj.bound_box]
    return (Vector([min(c[i] for c in corners) for i in range(3)]),
            Vector([max(c[i] for c in corners) for i in range(3)]))


def _overlap(a, b):
    return all(a[0][i] < b[1][i] and b[0][i] < a[1][i] for i in range(3))


def _place_clear_of(obj, others, gap=0.5):
    """Move the new rig (and its mannequin) along +X past every visible object it would stand inside: it stays on
    the floor, and what the user had is left where it was."""
    boxes = [_world_box([other]) for other in others if other.type not in _NO_VOLUME]
    own = _world_box([obj] + list(obj.children))
    shift = 0.0
    while True:
        moved = (own[0] + Vector((shift, 0.0, 0.0)), own[1] + Vector((shift, 0.0, 0.0)))
        blocking = [box for box in boxes if _overlap(moved, box)]
        if not blocking:
            break
        shift = max(box[1].x for box in blocking) - own[0].x + gap
    obj.location.x += shift


def _window_region(area):
    return next(region for region in area.regions if region.type == 'WINDOW')


classes = (MODDM_OT_generate, MODDM_OT_continue_action, MODDM_OT_fill_gap, MODDM_OT_regenerate_range,
           MODDM_OT_segment_add, MODDM_OT_segment_remove, MODDM_OT_create_reference_armature, MODDM_OT_retarget_action,
           MODDM_OT_bone_map, MODDM_OT_save_rig_preset, MODDM_OT_check_rig_preset, MODDM_OT_vrm_bone_map,
           MODDM_OT_import_vrm)
