"""Seconds per simulated frame of the skin wrinkles (goal: at most 1 s per frame).

    nice .venv/bin/python benchmarks/bench_wrinkles.py [--frames 24] [--model PATH]

The packaged hand's thumb adduction (``flat`` -> ``thumb_adduction`` over ``--frames``), the
cloth at the add-on's real settings (``rendering.wrinkles.SKIN_PARAMETERS``), baked once;
prints the skin size, seconds per frame, and the checks' numbers as JSON. Without the packaged
model it measures the stand-in finger instead and says so.
"""

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT / "tests"))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--model", default="")
    ap.add_argument("--standin", action="store_true", help="measure the stand-in finger")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="override wrinkle settings (see rendering.wrinkles.SKIN_PARAMETERS)")
    args = ap.parse_args(argv)

    import bpy
    import numpy as np

    import wrinkle_demo

    bpy.ops.wm.read_factory_settings(use_empty=True)
    wrinkle_demo.load_addon_once()
    from nimble_hand.rendering import wrinkle_bake as WB
    from nimble_hand.rendering import wrinkles as W

    packaged = (ROOT / "nimble_addon" / "data" / "nimble_model.npz").is_file()
    scene = bpy.context.scene
    if args.standin or (not packaged and not args.model):
        import wrinkle_standin as S

        what = "stand-in finger (the packaged model is not built)" if not packaged \
            else "stand-in finger"
        arm, skin, _, _ = S.build_standin(n_around=64, n_along=90)
        S.animate_bend(arm, np.radians(45), 1, args.frames)
        pin = S.free_weights(skin)
    else:
        what = "packaged hand" if not args.model else f"hand from {args.model}"
        arm = wrinkle_demo.adduction_hand(args.frames, args.model)
        skin = W.skin_of(arm)
        pin = None
        # as docs/WRINKLES.md recommends: the cloth starts from skin kept outside the muscles
        arm.nimble.use_collision = True
        arm.nimble.collision_in_viewport = True
    n_verts = len(skin.data.vertices)
    scene.frame_set(args.frames)
    plain = W.evaluated_co(skin)
    if pin is None:
        arm.nimble.use_wrinkles = True
    W.enable_wrinkles(arm, pin_weights=pin, **wrinkle_demo.parse_settings(args.set))
    pin_used = W.compute_pin_weights(arm) if pin is None else pin
    t0 = time.perf_counter()
    WB.bake_wrinkles(arm, 1, args.frames)
    dt = time.perf_counter() - t0
    scene.frame_set(args.frames)
    cloth = W.evaluated_co(skin)
    out = {
        "what": what,
        "skin_vertices": n_verts,
        "free_vertices": int(np.count_nonzero(np.asarray(pin_used) < 0.999)),
        "frames": args.frames,
        "quality_steps": W.wrinkle_modifier(arm).settings.quality,
        "seconds_total": round(dt, 3),
        "seconds_per_frame": round(dt / args.frames, 4),
        "goal_seconds_per_frame": 1.0,
    }
    if pin is None:
        out.update(W.compare(arm, plain, cloth))
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
