"""The wrinkle demonstration: the packaged hand's thumb adducts (library pose
``flat`` -> ``thumb_adduction``), the skin is simulated as cloth, and the purlicue is rendered
without and with the wrinkles: docs/images/wrinkles_before.png and wrinkles_after.png.

    .venv/bin/python scripts/wrinkle_demo.py [--frames 24] [--samples 48] [--size 720 540]
        [--model PATH] [--blend docs/wrinkle_demo.blend] [--no-render]

Prints the fold depths with and without cloth, the largest offset from the plain surface and
the simulation time per frame as one JSON line.
"""

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_addon():
    """Import the repository as the ``nimble_hand`` package and register it."""
    import bpy  # noqa: F401 - before the add-on

    spec = importlib.util.spec_from_file_location(
        "nimble_hand", ROOT / "__init__.py", submodule_search_locations=[str(ROOT)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["nimble_hand"] = mod
    spec.loader.exec_module(mod)
    mod.register()
    return mod


def adduction_hand(frames, model_path=""):
    """A hand keyed from ``flat`` (frame 1) to ``thumb_adduction`` (frame ``frames``)."""
    import bpy

    from nimble_hand.rig import animation

    res = bpy.ops.nimble.add_hand(model_path=model_path)
    if res != {"FINISHED"}:
        raise RuntimeError(f"add_hand: {res}")
    arm = bpy.context.view_layer.objects.active
    names = animation.preset_names(arm)
    for need in ("flat", "thumb_adduction"):
        if need not in names:
            raise RuntimeError(f"the model's pose library has no {need!r} ({names})")
    animation.animate_presets(arm, ["flat", "thumb_adduction"], frame_start=1,
                              frame_step=frames - 1)
    try:
        animation.bake_slerp(arm, 1, frames)
    except Exception as exc:  # noqa: BLE001 - component-wise keys are fine too
        print("bake_slerp skipped:", exc)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    # the cloth starts from skin kept outside the muscles (docs/WRINKLES.md)
    arm.nimble.use_collision = True
    arm.nimble.collision_in_viewport = True
    return arm


_LOADED = []


def load_addon_once():
    if not _LOADED:
        _LOADED.append(load_addon())
    return _LOADED[0]


def setup_render(scene, arm, size, samples):
    import bpy
    import numpy as np
    from mathutils import Vector

    from nimble_hand.nimble_addon import wrinkle_weights as ww
    from nimble_hand.nimble_addon.constants import blender_to_model
    from nimble_hand.nimble_addon.mesh import vertex_normals
    from nimble_hand.rendering import camera as rcam
    from nimble_hand.rendering import wrinkles as W
    from nimble_hand.rig.util import hand_meshes

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "AgX"

    meshes = hand_meshes(arm)
    for tissue, obj in meshes.items():
        obj.hide_render = tissue != "skin"
    try:
        from nimble_hand.rendering import material as rmat
        from nimble_hand.rig.models import get_model

        rmat.setup_hand_materials(meshes, get_model(arm.nimble.model_path), name=arm.name)
    except Exception as exc:  # noqa: BLE001 - the rig's default skin material is fine
        print("skin material: using the rig's default:", exc)

    world = bpy.data.worlds.new("Wrinkle Demo World")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.055, 0.06, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world

    # frame the purlicue from the back of the hand, slightly radial
    skin = meshes["skin"]
    scene.frame_set(scene.frame_end)
    co = W.evaluated_co(skin)
    rest = blender_to_model(W.rest_skin(arm, skin))
    joints = blender_to_model(W.rest_joints(arm))
    near = ww.purlicue_region(rest, joints, radius=28.0)
    faces = W._faces(skin.data)
    normals = vertex_normals(co, faces)
    web = ww.purlicue_region(rest, joints, radius=10.0)
    n = normals[web].mean(axis=0)
    n /= np.linalg.norm(n)
    world_m = np.array(skin.matrix_world)
    pts = co[near] @ world_m[:3, :3].T + world_m[:3, 3]
    n_world = world_m[:3, :3] @ n
    rcam.frame_hand(scene, pts, direction=n_world / np.linalg.norm(n_world), focal_mm=60.0,
                    margin=0.06)
    cam = scene.camera
    # a key light from above the camera and a soft fill
    centre = Vector(pts.mean(axis=0))
    cam_pos = cam.matrix_world.translation
    up = cam.matrix_world.to_3x3() @ Vector((0, 1, 0))
    right = cam.matrix_world.to_3x3() @ Vector((1, 0, 0))
    # the key light grazes the surface from above (it brings out the folds); a dim fill
    for name, offset, power, size_m in (("Key", up * 0.35 + right * 0.1, 10.0, 0.08),
                                        ("Fill", -right * 0.3 - up * 0.05, 2.0, 0.4)):
        light = bpy.data.lights.new(name, "AREA")
        light.energy, light.size = power, size_m
        obj = bpy.data.objects.new(name, light)
        scene.collection.objects.link(obj)
        obj.location = cam_pos + offset
        obj.rotation_euler = (centre - obj.location).to_track_quat("-Z", "Y").to_euler()
    return cam


def render_to(scene, path):
    import bpy

    path.parent.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(path)
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.render.render(write_still=True)


def parse_settings(items):
    """["key=value", ...] -> {key: value} typed like the defaults in rendering.wrinkles."""
    from nimble_hand.rendering import wrinkles as W

    defaults = {**W.SKIN_PARAMETERS, **W.COLLISION_PARAMETERS, "max_offset": W.MAX_OFFSET,
                "pin_floor": W.ww.PIN_FLOOR}
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in defaults:
            raise SystemExit(f"--set {item}: unknown setting {key!r}")
        kind = type(defaults[key])
        out[key] = (value.lower() in ("1", "true", "yes")) if kind is bool else kind(value)
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--size", type=int, nargs=2, default=(720, 540))
    ap.add_argument("--model", default="", help="model path (default: the packaged model)")
    ap.add_argument("--blend", default="", help="also save the scene to this .blend")
    ap.add_argument("--out", default=str(ROOT / "docs" / "images"))
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--after-only", action="store_true", help="render only the cloth image")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="override wrinkle settings (see rendering.wrinkles.SKIN_PARAMETERS)")
    args = ap.parse_args(argv)

    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    load_addon_once()
    from nimble_hand.rendering import wrinkle_bake as WB
    from nimble_hand.rendering import wrinkles as W

    arm = adduction_hand(args.frames, args.model)
    scene = bpy.context.scene
    skin = W.skin_of(arm)
    scene.frame_set(args.frames)
    plain = W.evaluated_co(skin)

    arm.nimble.use_wrinkles = True
    overrides = parse_settings(args.set)
    if overrides:
        W.enable_wrinkles(arm, **overrides)
    t0 = time.perf_counter()
    WB.bake_wrinkles(arm, 1, args.frames)
    sim_s = time.perf_counter() - t0
    scene.frame_set(args.frames)
    cloth = W.evaluated_co(skin)
    report = W.compare(arm, plain, cloth)
    report["seconds_per_frame"] = sim_s / args.frames
    report["frames"] = args.frames
    print(json.dumps(report))

    if not args.no_render:
        out = Path(args.out)
        setup_render(scene, arm, tuple(args.size), args.samples)
        scene.frame_set(args.frames)
        render_to(scene, out / "wrinkles_after.png")
    if not args.no_render and not args.after_only:
        arm.nimble.use_wrinkles = False
        scene.frame_set(args.frames)
        render_to(scene, out / "wrinkles_before.png")
        arm.nimble.use_wrinkles = True
        WB.bake_wrinkles(arm, 1, args.frames)
        print("wrote", out / "wrinkles_before.png", out / "wrinkles_after.png")
    if args.blend:
        bpy.ops.wm.save_as_mainfile(filepath=str(Path(args.blend).resolve()))
        print("saved", args.blend)
    return report


if __name__ == "__main__":
    main()
