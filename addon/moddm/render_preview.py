"""Render a preview strip of a motion (a few frames side by side in one PNG), headless with Cycles on the CPU:

  blender -b -P addon/moddm/render_preview.py -- (--motion X.npy | --prompt "...") --out strip.png
          [--frames 5] [--size 256] [--samples 16] [--seconds S] [--seed N] [--model DIR]

X.npy holds HumanML3D features (frames, 263) or joint positions (frames, 22, 3), Y up, metres."""
import os
import sys

if __name__ == "__main__":  # run as a script: import the add-on package from the folder above
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from moddm.render_preview import main
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []))

import argparse  # noqa: E402
import tempfile  # noqa: E402

import bpy  # noqa: E402
import numpy as np  # noqa: E402
from mathutils import Vector  # noqa: E402

from . import generation, keying, native  # noqa: E402
from .compat import node_tree  # noqa: E402
from .armature import create_reference_armature  # noqa: E402
from .native import ModdmError  # noqa: E402
from .retarget import RigBinding  # noqa: E402


def load_joints(args):
    skeleton = native.Skeleton()
    if args.motion:
        if not os.path.isfile(args.motion):
            raise ModdmError(f"no motion file at '{args.motion}'")
        motion = np.load(args.motion)
        if motion.ndim == 3:
            return motion.astype(np.float64)
        return generation.decode(motion, skeleton, foot_contacts=True)
    request = generation.Request(args.prompt, args.seconds, 1, None, args.steps, args.seed)  # the model's guidance
    features = generation.generate(request, generation.resolve_model_dir(args.model))[0]
    return generation.decode(features, skeleton, foot_contacts=True)


def _material(name, colour, roughness=0.6):
    material = bpy.data.materials.new(name)
    shader = node_tree(material).nodes["Principled BSDF"]
    shader.inputs["Base Color"].default_value = (*colour, 1.0)
    shader.inputs["Roughness"].default_value = roughness
    return material


def _floor():
    bpy.ops.mesh.primitive_plane_add(size=40.0)
    floor = bpy.context.active_object
    material = _material("floor", (0.8, 0.8, 0.8), 0.9)
    nodes, links = material.node_tree.nodes, material.node_tree.links
    checker = nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = 40.0  # 1 m squares: shows how far the character travels
    checker.inputs["Color1"].default_value = (0.55, 0.55, 0.58, 1.0)
    checker.inputs["Color2"].default_value = (0.35, 0.35, 0.38, 1.0)
    links.new(checker.outputs["Color"], nodes["Principled BSDF"].inputs["Base Color"])
    floor.data.materials.append(material)


def build_scene(joints, size, samples):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    obj = create_reference_armature(bpy.context)
    keying.key_joints(scene, RigBinding(obj, 'REFERENCE'), joints, "preview", native.Skeleton().fps)
    for child in obj.children:
        child.data.materials.append(_material("mannequin", (0.9, 0.3, 0.06), 0.45))
    obj.hide_render = True
    _floor()
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", 'SUN'))
    sun.data.energy = 3.5
    sun.rotation_euler = (0.7, 0.2, 0.6)
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    background = node_tree(world).nodes["Background"]
    background.inputs["Color"].default_value = (0.55, 0.62, 0.72, 1.0)
    background.inputs["Strength"].default_value = 0.8
    scene.world = world
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    camera.data.lens = 35
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = 'PNG'
    return obj, camera


def render_strip(joints, out, frames=5, size=256, samples=16):
    """Render `frames` evenly spaced frames, the camera following the pelvis, side by side into `out`."""
    obj, camera = build_scene(joints, size, samples)
    scene = bpy.context.scene
    picks = np.linspace(scene.frame_start, scene.frame_end, frames).round().astype(int)
    tiles = []
    with tempfile.TemporaryDirectory() as folder:
        for i, frame in enumerate(picks):
            scene.frame_set(int(frame))
            pelvis = obj.matrix_world @ obj.pose.bones["pelvis"].head
            target = Vector((pelvis.x, pelvis.y, 0.8))
            camera.location = target + Vector((1.7, -2.4, 0.45))
            camera.rotation_euler = (camera.location - target).to_track_quat('Z', 'Y').to_euler()
            scene.render.filepath = os.path.join(folder, f"tile{i}.png")
            bpy.ops.render.render(write_still=True)
            image = bpy.data.images.load(scene.render.filepath)
            pixels = np.empty(size * size * 4, dtype=np.float32)
            image.pixels.foreach_get(pixels)
            tiles.append(pixels.reshape(size, size, 4))
            bpy.data.images.remove(image)
            print(f"render_preview: frame {frame} ({i + 1}/{frames})", flush=True)
    gap = np.ones((size, 4, 4), dtype=np.float32)
    strip = np.concatenate([part for tile in tiles for part in (tile, gap)][:-1], axis=1)
    height, width = strip.shape[:2]
    image = bpy.data.images.new("strip", width, height, alpha=True)
    image.pixels.foreach_set(strip.ravel())
    image.filepath_raw = os.path.abspath(out)
    image.file_format = 'PNG'
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    image.save()
    return out


def main(argv):
    parser = argparse.ArgumentParser(prog="blender -b -P addon/moddm/render_preview.py --")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--motion")
    source.add_argument("--prompt")
    parser.add_argument("--out", required=True)
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None, help="default: all of the model's")
    parser.add_argument("--model", default="")
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:
        return stop.code
    try:
        if args.frames < 1 or args.size < 16 or args.samples < 1:
            raise ModdmError("--frames, --size and --samples must be at least 1, 16 and 1")
        print(f"render_preview: wrote {render_strip(load_joints(args), args.out, args.frames, args.size, args.samples)}")
    except ModdmError as error:
        print(f"render_preview: {error}", file=sys.stderr)
        return 1
    return 0
