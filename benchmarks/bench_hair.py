"""Render cost of the fine hair: Cycles seconds per sample of the dataset preset with
``hair: false`` and ``hair: true``, rendered alternately on the same samples (so machine load
hits both alike).

    .venv/bin/python benchmarks/bench_hair.py [--samples 3] [--seed 0] [--resolution 256]
        [--out /tmp/hair_cost]

Each sample of the default dataset job (at ``--resolution``) is rendered by the batch CLI
without, then with hair (``--only`` that id); the Cycles time each writes into its annotation
(``render_seconds``) is compared: mean per sample and the ratio with / without.
"""

import argparse
import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def render(job, out, sid):
    cmd = ["nice", "-n", "10", str(ROOT / ".venv/bin/python"), str(ROOT / "rendering/run_cli.py"),
           "batch", "--job", str(job), "--out", str(out), "--only", sid]
    subprocess.run(cmd, check=True, capture_output=True)
    return json.loads((out / f"{sid}.json").read_text())["render_seconds"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--out", type=Path, default=Path("/tmp/hair_cost"))
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    times = {"off": [], "on": []}
    for name in times:
        job = {"samples": a.samples, "seed": a.seed, "resolution": [a.resolution] * 2,
               "hair": name == "on"}
        (a.out / f"{name}.json").write_text(json.dumps(job))
    for i in range(a.samples):
        sid = f"{i:06d}"
        for name in times:
            t = render(a.out / f"{name}.json", a.out / name, sid)
            times[name].append(t)
            print(f"{sid} hair {name}: {t:.2f} s", flush=True)
    off, on = (sum(times[k]) / len(times[k]) for k in ("off", "on"))
    print(f"mean Cycles s/sample: hair off {off:.2f}, on {on:.2f}; ratio on/off {on / off:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
