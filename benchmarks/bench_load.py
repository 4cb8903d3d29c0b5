"""Load time and size of the packaged model (nimble_addon/data/nimble_model.npz).

Run: .venv/bin/python benchmarks/bench_load.py [path]   (prints figures; asserts nothing)
"""

import sys
import time
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import nimble_addon


def main(argv):
    path = Path(argv[1]) if len(argv) > 1 else nimble_addon.PACKAGED_MODEL_PATH
    if not path.is_file():
        print(f"{path}: not built (run `python -m nimble_addon.build`)")
        return 1
    size = path.stat().st_size
    times = []
    for _ in range(5):
        t = time.perf_counter()
        model = nimble_addon.load_model(path) if argv[1:] else nimble_addon.load_model()
        times.append(time.perf_counter() - t)
    print(f"file            {path}")
    print(f"size            {size / 1e6:.2f} MB (textures: {model.has_textures})")
    print(f"load_model()    first {times[0]:.3f} s, best {min(times):.3f} s (of {len(times)})")
    with zipfile.ZipFile(path) as z:
        entries = sorted(z.infolist(), key=lambda i: -i.compress_size)[:8]
    print("largest entries " + ", ".join(f"{i.filename[:-4]} {i.compress_size / 1e6:.2f} MB"
                                          for i in entries))
    t = time.perf_counter()
    model.forward(theta=[0.0] * 30, beta=[0.0] * 20)
    print(f"forward (B=1)   {time.perf_counter() - t:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
