"""Close-ups of the skin under the studio HDRI: nails (back of the fingers), palm creases,
knuckles and the dorsum's pores, for three skin types (α along the first appearance component,
chosen by the ITA angle of the mean albedo: Fitzpatrick I, III and VI), with the forearm.

    .venv/bin/python scripts/render_skin_closeups.py --out /tmp/closeups [--model M.npz]
        [--size 320] [--samples 48] [--sheet docs/images/skin_closeups.jpg]
        [--views nails,palm,knuckles,pores] [--hair]

Each tile is framed on a part of the skin (``rendering.camera.frame_hand`` on those vertices).
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "rendering"))
sys.path.insert(0, str(ROOT))

#: ITA° targets of the three skin types shown (Del Bino et al. 2006 classes: I > 55, III 28-41,
#: VI < -30).
TYPES = (("I", 60.0), ("III", 34.0), ("VI", -45.0))
VIEWS = ("nails", "palm", "knuckles", "pores")


def ita_of(model, alpha):
    import colour

    d = model.textures(alpha)["diffuse"][0][::8, ::8].reshape(-1, 3)
    lin = np.where(d <= 0.04045, d / 12.92, ((d + 0.055) / 1.055) ** 2.4).mean(0)
    lab = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(lin, apply_cctf_decoding=False))
    return math.degrees(math.atan2(lab[0] - 50.0, lab[2]))


def alpha_for_ita(model, target):
    """α = (a, 0, ..., 0) whose mean albedo has ITA closest to ``target`` (a in [-2.5, 2.5])."""
    grid = np.linspace(-2.5, 2.5, 21)
    itas = [ita_of(model, np.r_[a, np.zeros(9)]) for a in grid]
    a = grid[int(np.argmin(np.abs(np.array(itas) - target)))]
    return np.r_[a, np.zeros(9)]


def view_points(model, out, view):
    """(skin vertex indices, direction towards the camera (3,) model frame) of a close-up."""
    skin = out.skin_v[0]
    j = out.joints[0]
    mcp = j[[6, 11, 16, 21]]
    palm_n = np.array([0.0, -1.0, 0.0])  # the model frame's palm normal (root rotation 0)
    centre = skin.mean(0)
    side = (skin - centre) @ palm_n
    if view == "nails":
        tips = j[[9, 14, 19, 24]]
        d = np.min(np.linalg.norm(skin[:, None] - tips[None], axis=2), axis=1)
        idx = np.nonzero(d < 22.0)[0]
        direction = -palm_n + 0.25 * (tips.mean(0) - j[0]) / np.linalg.norm(tips.mean(0) - j[0])
    elif view == "palm":
        d = np.linalg.norm(skin - (0.5 * j[0] + 0.5 * mcp.mean(0)), axis=1)
        idx = np.nonzero((d < 50.0) & (side > 0))[0]
        direction = palm_n
    elif view == "knuckles":
        d = np.min(np.linalg.norm(skin[:, None] - j[[7, 12, 17, 22, 11, 16]][None], axis=2), axis=1)
        idx = np.nonzero((d < 22.0) & (side < 0))[0]
        direction = -palm_n
    else:  # pores: a small patch of the dorsum
        c = 0.5 * (j[0] + mcp.mean(0))
        d = np.linalg.norm(skin - c, axis=1)
        idx = np.nonzero((d < 14.0) & (side < 0))[0]
        direction = -palm_n + 0.3 * np.cross(palm_n, mcp[0] - mcp[3]) / np.linalg.norm(
            mcp[0] - mcp[3]
        )
    return idx, direction / np.linalg.norm(direction)


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--model", default="")
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--sheet", type=Path)
    ap.add_argument("--forearm-mm", type=float, default=240.0)
    ap.add_argument("--views", default=",".join(VIEWS), help="comma-separated subset of "
                    + ", ".join(VIEWS))
    ap.add_argument("--hair", action="store_true", help="with the fine hair (rendering/hair.py)")
    a = ap.parse_args(argv)
    views = [v for v in a.views.split(",") if v]
    if not views or any(v not in VIEWS for v in views):
        print(f"error: --views: choose from {', '.join(VIEWS)}", file=sys.stderr)
        return 2
    from run_cli import load_extension

    ext = load_extension()
    import bpy
    from nimble_hand.nimble_addon import MODEL_TO_BLENDER
    from nimble_hand.rendering import camera as rcam
    from nimble_hand.rendering import hair as rhair
    from nimble_hand.rendering import presets as rpresets
    from nimble_hand.rendering import world as rworld
    from nimble_hand.rendering.batch import _save_png, clear_scene
    from nimble_hand.rendering.scene import HandScene, load_model_for, set_extra_light

    del ext
    scene = bpy.context.scene
    clear_scene(scene)
    rpresets.apply_preset(scene, "dataset", resolution=(a.size, a.size), samples=a.samples)
    model = load_model_for(a.model)
    hand = HandScene(scene, model=model, tissues=("skin",), builder="mesh", forearm_mm=a.forearm_mm)
    if a.hair:
        rhair.add_hair(hand.meshes["skin"], model)
    a.out.mkdir(parents=True, exist_ok=True)
    M = np.asarray(MODEL_TO_BLENDER)
    tiles = []
    for label, ita in TYPES:
        alpha = alpha_for_ita(model, ita)
        # an open, flat hand: nails, palm and knuckles all face their camera
        hand.set_params(
            pose_aa=np.zeros((20, 3)), beta=np.zeros(20), alpha=alpha, root_rotation=np.zeros(3)
        )
        rhair.set_hair_alpha(hand.meshes["skin"], model, alpha)
        out = hand._out
        for view in views:
            idx, direction = view_points(model, out, view)
            rworld.setup_world(scene, "studio", 30.0, 1.0)
            pts = out.skin_v[0][idx] @ M[:3, :3].T / 1.0 + M[:3, 3]
            d_bl = M[:3, :3] @ direction
            d_bl = d_bl / np.linalg.norm(d_bl)
            rcam.frame_hand(scene, pts, direction=d_bl, focal_mm=85.0, margin=0.05)
            # a soft key light from above the camera's side, as in a photographer's close-up
            up = np.array([0.0, 0.0, 1.0])
            key = d_bl + 0.6 * (up - (up @ d_bl) * d_bl)
            key /= np.linalg.norm(key)
            set_extra_light(
                scene,
                {
                    "power": 6.0,
                    "size": 0.3,
                    "temperature_k": 5200.0,
                    "azimuth": math.degrees(math.atan2(key[1], key[0])),
                    "elevation": math.degrees(math.asin(key[2])),
                    "distance": 0.5,
                },
                target=pts.mean(0),
            )
            bpy.ops.render.render()
            path = a.out / f"{label}_{view}.png"
            _save_png(scene, path)
            tiles.append((label, view, path))
            print(f"{path} (alpha[0] = {alpha[0]:+.2f}, ITA target {ita})", flush=True)
    if a.sheet:
        from PIL import Image, ImageDraw

        s = a.size
        sheet = Image.new("RGB", (s * len(views), s * len(TYPES)), "white")
        for k, (label, view, path) in enumerate(tiles):
            im = Image.open(path).convert("RGB")
            ImageDraw.Draw(im).text((6, 4), f"{label} {view}", fill=(255, 255, 255))
            sheet.paste(im, ((k % len(views)) * s, (k // len(views)) * s))
        sheet.save(a.sheet, quality=85)
        print(a.sheet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
