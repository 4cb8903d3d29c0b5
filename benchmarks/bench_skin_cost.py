"""Render time per sample of the dataset preset, this checkout against a baseline checkout,
measured alternately on the same samples (so machine load hits both alike).

    .venv/bin/python benchmarks/bench_skin_cost.py --baseline /path/to/old/checkout
        [--samples 3] [--seed 0] [--out /tmp/skin_cost]

Each sample of the default dataset job is rendered by the baseline's batch CLI, then by this
one's (``--only`` that id), and the Cycles time each writes into its annotation
(``render_seconds``) is compared: mean per sample and the ratio this / baseline.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def render(checkout, job, out, sid):
    cmd = [
        "nice",
        "-n",
        "10",
        str(ROOT / ".venv/bin/python"),
        str(Path(checkout) / "rendering/run_cli.py"),
        "batch",
        "--job",
        str(job),
        "--out",
        str(out),
        "--only",
        sid,
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    return json.loads((out / f"{sid}.json").read_text())["render_seconds"]


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--baseline", required=True, type=Path)
    ap.add_argument("--samples", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("/tmp/skin_cost"))
    a = ap.parse_args(argv)
    if not (a.baseline / "rendering/run_cli.py").is_file():
        print(f"error: {a.baseline} is not a checkout of this extension", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    job = a.out / "job.json"
    job.write_text(json.dumps({"samples": a.samples, "seed": a.seed}))
    times = {"baseline": [], "this": []}
    for i in range(a.samples):
        sid = f"{i:06d}"
        for name, checkout in (("baseline", a.baseline), ("this", ROOT)):
            t = render(checkout, job, a.out / name, sid)
            times[name].append(t)
            print(f"{sid} {name}: {t:.1f} s", flush=True)
    mb, mt = (sum(v) / len(v) for v in (times["baseline"], times["this"]))
    print(f"Cycles per sample: baseline {mb:.1f} s, this {mt:.1f} s, ratio {mt / mb:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
