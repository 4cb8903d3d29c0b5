"""Before/after contact sheet of two render folders of the same job (same sample ids):
rows alternate "before" and "after", ``cols`` samples per row pair.

    .venv/bin/python benchmarks/realism/before_after.py BEFORE_DIR AFTER_DIR OUT.jpg
        [--tile 128] [--cols 12]
"""

import argparse
import sys
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--tile", type=int, default=128)
    ap.add_argument("--cols", type=int, default=12)
    a = ap.parse_args(argv)
    from PIL import Image, ImageDraw

    ids = sorted(p.stem for p in a.before.glob("*.png") if (a.after / p.name).is_file())
    if not ids:
        print(f"error: no common samples in {a.before} and {a.after}", file=sys.stderr)
        return 2
    t, cols = a.tile, a.cols
    pairs = -(-len(ids) // cols)
    sheet = Image.new("RGB", (cols * t, pairs * 2 * t), "white")
    for i, sid in enumerate(ids):
        for row, folder in enumerate((a.before, a.after)):
            im = Image.open(folder / f"{sid}.png").convert("RGB").resize((t, t), Image.LANCZOS)
            if i % cols == 0:
                ImageDraw.Draw(im).text((3, 2), ("before", "after")[row], fill=(255, 255, 255))
            sheet.paste(im, ((i % cols) * t, ((i // cols) * 2 + row) * t))
    sheet.save(a.out, quality=85)
    print(a.out, f"{a.out.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
