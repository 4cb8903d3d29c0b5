"""Render the rig figures of docs/RIG.md: the packaged hand's skin in library poses, with a
plain matte material (so the shading shows the geometry, not the textures), Cycles CPU.

    nice .venv/bin/python scripts/render_rig_images.py [--size 480x360] [--samples 16]
        [--out docs/images] [--model PATH] [POSE:VIEW ...]

POSE is a library pose name, ``mean`` or ``random<seed>``; VIEW is dorsal, palmar, radial or
ulnar. Default: fist:palmar point:radial thumb_adduction:dorsal -> rig_<pose>.png. The
extension is built and installed from its zip in a temporary Blender user folder.
"""

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="nimble_rig_images_")
sys.path.insert(0, str(ROOT / "tests"))

#: camera directions in Blender's frame (fingers +x, thumb side +y, dorsum +z)
VIEWS = {"dorsal": (0.25, 0.35, 1.0), "palmar": (0.25, 0.35, -1.0), "radial": (0.25, 1.0, 0.2),
         "ulnar": (0.3, -1.0, 0.2)}
DEFAULT = ("fist:palmar", "point:radial", "thumb_adduction:dorsal")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shots", nargs="*", default=DEFAULT)
    ap.add_argument("--size", default="480x360")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--out", default=str(ROOT / "docs" / "images"))
    ap.add_argument("--model", default="")
    args = ap.parse_args(argv)

    import importlib

    import bpy
    import numpy as np
    from blender_helpers import build_zip, install_and_enable

    addon = install_and_enable(build_zip(tempfile.mkdtemp(prefix="nimble_zip_")))
    params = importlib.import_module(addon.__name__ + ".rig.params")
    util = importlib.import_module(addon.__name__ + ".rig.util")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    assert bpy.ops.nimble.add_hand(model_path=args.model) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    meshes = util.hand_meshes(arm)
    for tissue in ("muscle", "bone"):
        meshes[tissue].hide_render = True
    skin = meshes["skin"]
    mat = bpy.data.materials.new("rig figure skin")
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.8, 0.55, 0.45, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.6
    skin.data.materials.clear()
    skin.data.materials.append(mat)
    skin.data.shade_smooth()
    surface = np.array([d.value for d in skin.data.attributes["nimble_surface"].data])

    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = args.samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = map(int, args.size.split("x"))
    scene.world = bpy.data.worlds.new("rig figure world")
    scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs[0].default_value = (0.25, 0.27, 0.3, 1.0)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3.5
    sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
    scene.collection.objects.link(sun)
    camera = importlib.import_module(addon.__name__ + ".rendering.camera")

    for shot in args.shots:
        pose, _, view = shot.partition(":")
        params.reset(arm, ("pose",))
        if pose.startswith("random"):
            params.randomize(arm, ("pose",), 1.0, int(pose[6:] or 0))
        elif pose != "mean":
            assert bpy.ops.nimble.apply_pose(name=pose) == {"FINISHED"}
        co = params.evaluated_vertices(arm)["skin"][1][surface]
        d = np.asarray(VIEWS[view or "dorsal"], float)
        camera.frame_hand(scene, co, direction=d / np.linalg.norm(d), focal_mm=50, margin=0.06)
        scene.render.filepath = str(Path(args.out) / f"rig_{pose}.png")
        bpy.ops.render.render(write_still=True)
        print("wrote", scene.render.filepath)


if __name__ == "__main__":
    main()
