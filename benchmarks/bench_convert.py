"""Converter speed per sample on a core-made batch (the annotations and hand masks the batch
writes, images drawn from the masks): ``.venv/bin/python benchmarks/bench_convert.py [N] [SIZE]``.
Also the per-sample ground-truth cost (rasterized masks, visibility, poses)."""

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import test_convert  # noqa: E402

import nimble_addon  # noqa: E402
from nimble_addon.convert import convert  # noqa: E402


def main(n=8, size=256):
    test_convert.SIZE = (size, size)
    model = nimble_addon.load_model()
    with tempfile.TemporaryDirectory(prefix="bench_convert_") as d:
        t = time.perf_counter()
        batch = test_convert.make_batch(Path(d) / "batch", model, n=n)
        gt_s = (time.perf_counter() - t) / n
        print(f"{n} samples at {size}x{size} (1-2 hands): ground truth + masks "
              f"{gt_s * 1000:.0f} ms per sample")
        for fmt in ("coco", "freihand", "npz"):
            t = time.perf_counter()
            convert(batch, fmt, Path(d) / fmt)
            print(f"convert --to {fmt}: {(time.perf_counter() - t) / n * 1000:.0f} ms per sample")


if __name__ == "__main__":
    main(*map(int, sys.argv[1:]))
