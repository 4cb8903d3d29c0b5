"""Build a NIMBLE hand with the packaged model and render one PNG headless (Cycles, CPU).

    .venv/bin/python scripts/render_demo.py [--out output/render_demo.png]
        [--preset preview] [--size 512] [--hdri studio] [--samples N] [--forearm-mm 240]

It runs the extension's command line on the bpy module (the plain-Python form of
``blender -b -c nimble_render render ...``) and prints where the PNG went.
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "rendering"))

# The model's relaxed "rest" pose preset, the mean shape and the mean appearance.
DEMO_POSE = "rest"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "output" / "render_demo.png"),
                    help="the PNG (the README's image is made with --out "
                         "docs/images/render_demo.png)")
    ap.add_argument("--preset", default="preview")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--hdri", default="studio")
    ap.add_argument("--samples", type=int, default=None)
    ap.add_argument("--forearm-mm", type=float, default=240.0,
                    help="forearm grown from the wrist (0 = the hand alone)")
    a = ap.parse_args(argv)

    packaged = ROOT / "nimble_addon" / "data" / "nimble_model.npz"
    if not packaged.is_file():
        print(f"error: the packaged NIMBLE model is missing ({packaged}).\n"
              "Build it with `.venv/bin/python -m nimble_addon.build`, or render the authors' "
              "model with\n  .venv/bin/python rendering/run_cli.py render --model "
              "/path/to/NIMBLE_folder --out hand.png", file=sys.stderr)
        return 2
    from run_cli import load_extension

    ext = load_extension()
    args = ["render", "--out", a.out, "--preset", a.preset, "--resolution", str(a.size),
            str(a.size), "--hdri", a.hdri, "--pose", DEMO_POSE,
            "--azimuth", "-60", "--elevation", "40", "--focal-mm", "60"]
    if a.samples:
        args += ["--samples", str(a.samples)]
    if a.forearm_mm:  # the forearm is grown by the mesh builder (what dataset batches use)
        args += ["--builder", "mesh", "--forearm-mm", str(a.forearm_mm)]
    code = ext.cli_main(args)
    if code == 0:
        print(f"rendered {Path(a.out).resolve()}")
    return code


if __name__ == "__main__":
    sys.exit(main())
