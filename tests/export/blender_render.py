# tests/export/blender_render.py — Blender (background mode) imports an exported .glb and
# .bvh with its own importers and renders one frame to PNG: the glTF's skinned mesh seen
# through its "video camera", with a red ball at every joint of the BVH skeleton, so the
# picture shows whether the two files agree and whether the view matches the video.
#
#   blender -b --factory-startup -P tests/export/blender_render.py -- \
#       --glb motion.glb --bvh motion.bvh --frame 10 --out frame.png [--samples 32] [--side]
#       [--width 960 --height 540]
#
# Both files must be in the World frame (smpl/export/motion.h); the BVH in centimetres.
# It also prints, at that frame, the largest distance between the BVH joints and the
# glTF armature's joints as Blender poses them ("agreement: ... m"): both importers turn
# Y up into Blender's Z up the same way, so it is small when the files agree. --side
# renders from a camera 6 m to the body's side instead of the video camera.
import argparse
import math
import sys

import bpy
from mathutils import Vector

# Debian's Blender 3.4 glTF importer still uses np.bool, which numpy >= 1.24 removed (the
# importer also needs the python3-numpy package): put the alias back for this process.
try:
    import numpy
    if "bool" not in numpy.__dict__:
        numpy.bool = bool
except ImportError:
    sys.exit("blender_render: the glTF importer needs numpy: apt-get install -y python3-numpy")


def bvh_importer_shim():
    """Its BVH importer opens files with mode 'rU', which Python 3.11 rejects: give that
    module an open() without the 'U'."""
    import builtins
    import io_anim_bvh.import_bvh as m
    m.open = lambda path, mode="r", *a, **k: builtins.open(path, mode.replace("U", ""), *a, **k)


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="blender_render.py")
    p.add_argument("--glb", required=True)
    p.add_argument("--bvh", required=True)
    p.add_argument("--frame", type=int, default=0, help="video frame (0-based)")
    p.add_argument("--out", required=True)
    p.add_argument("--samples", type=int, default=32)
    p.add_argument("--side", action="store_true")
    p.add_argument("--width", type=int, default=960, help="image size: the video's, for its camera")
    p.add_argument("--height", type=int, default=540)
    return p.parse_args(argv)


def joint_positions(arm):
    """World positions of an armature's pose bones' heads, by bone name."""
    return {b.name: arm.matrix_world @ b.head for b in arm.pose.bones}


def main():
    a = parse_args()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 30  # the exporters' default; keyframe i lands on Blender frame i

    bpy.ops.import_scene.gltf(filepath=a.glb)
    gltf_objects = list(scene.objects)
    arm_gltf = next(o for o in gltf_objects if o.type == "ARMATURE")
    cam = next((o for o in gltf_objects if o.type == "CAMERA"), None)
    bvh_importer_shim()
    bpy.ops.import_anim.bvh(filepath=a.bvh, global_scale=0.01, frame_start=0, update_scene_fps=False,
                            update_scene_duration=True, axis_forward="-Z", axis_up="Y")
    arm_bvh = bpy.context.active_object
    # The glTF importer puts time t at frame t * fps (video frame k at frame k), the BVH
    # importer its first frame at frame 1 whatever frame_start says: line the BVH up.
    start = arm_gltf.animation_data.action.frame_range[0]
    shift = arm_bvh.animation_data.action.frame_range[0] - start
    for fc in arm_bvh.animation_data.action.fcurves:
        for k in fc.keyframe_points:
            for p in (k.co, k.handle_left, k.handle_right):
                p.x -= shift
    scene.frame_set(int(start) + a.frame)

    # The BVH joints against the glTF joints (Blender names the glTF bones after the nodes).
    pb, pg = joint_positions(arm_bvh), joint_positions(arm_gltf)
    common = [n for n in pb if n in pg]
    worst = max((pb[n] - pg[n]).length for n in common)
    print(f"blender_render: frame {a.frame}: {len(common)} joints in both files; agreement: {worst:.6f} m")

    # The body see-through, with a red ball at each BVH joint inside it (renderers do
    # not draw armatures).
    for o in gltf_objects:
        if o.type == "MESH":
            for mat in o.data.materials:
                mat.node_tree.nodes["Principled BSDF"].inputs["Alpha"].default_value = 0.45
    red = bpy.data.materials.new("bvh joints")
    red.diffuse_color = (0.9, 0.05, 0.05, 1)
    red.use_nodes = True
    red.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.9, 0.05, 0.05, 1)
    for n, p in pb.items():
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.03, location=p, segments=16, ring_count=8)
        bpy.context.active_object.data.materials.append(red)

    # Light and camera.
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", type="SUN"))
    sun.data.energy = 3
    sun.rotation_euler = (math.radians(50), 0, math.radians(30))
    scene.collection.objects.link(sun)
    scene.world = bpy.data.worlds.new("world")
    scene.world.color = (0.25, 0.27, 0.3)
    if a.side or cam is None:
        centre = sum((pg[n] for n in common), Vector()) / len(common)
        cdata = bpy.data.cameras.new("side")
        cam = bpy.data.objects.new("side", cdata)
        scene.collection.objects.link(cam)
        cam.location = centre + Vector((6, 0, 0.3))
        cam.rotation_euler = (Vector(centre) - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = a.width, a.height
    scene.render.resolution_percentage = 100
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = a.samples
    scene.cycles.use_denoising = False  # Debian builds Blender without OpenImageDenoise
    scene.render.filepath = a.out
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)
    print(f"blender_render: wrote {a.out} ({a.width}x{a.height}, camera {cam.name})")


main()
