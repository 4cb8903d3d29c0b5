"""Engine export benchmark: add_hand time (textured skin included), and the time and file size
of exporting an animation of the packaged hand as glTF and FBX.

    .venv/bin/python benchmarks/bench_engine_export.py [--frames 25] [--out /tmp/nimble_export]

Runs in a fresh Blender user folder (the extension is built and installed from zip). Prints
one line per figure; the files are written to --out (never into the repository).
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="nimble_bench_")
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=25)
    ap.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "nimble_export"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import numpy as np

    import bpy
    from blender_helpers import build_zip, install_and_enable, rig

    addon = install_and_enable(build_zip(tempfile.mkdtemp()))
    for label in ("cold", "warm"):
        t0, c0 = time.perf_counter(), time.process_time()
        bpy.ops.nimble.add_hand()
        print(f"add_hand ({label}): {time.perf_counter() - t0:.2f} s wall, "
              f"{time.process_time() - c0:.2f} s CPU")
    arm = bpy.context.view_layer.objects.active
    params, anim = rig(addon, "params"), rig(addon, "animation")
    rng = np.random.default_rng(0)
    keys = np.linspace(1, args.frames, 5).round()
    for f in keys:
        params.set_hand_params(arm, theta=rng.normal(size=30) * 0.8)
        anim.keyframe_pose(arm, float(f))
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, args.frames
    for fmt, ext, mode in (("GLTF", "glb", "KEYS"), ("GLTF", "glb", "FRAMES"),
                           ("FBX", "fbx", "KEYS")):
        path = out / f"hand_{mode.lower()}.{ext}"
        t0 = time.perf_counter()
        assert bpy.ops.nimble.export(filepath=str(path), format=fmt, correctives=mode) \
            == {"FINISHED"}
        print(f"export {fmt} {mode}, {args.frames} frames: {time.perf_counter() - t0:.1f} s, "
              f"{path.stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
