"""Render a batch job on a Ray cluster: one task per chunk of samples, into a shared folder.

    python scripts/ray_batch.py --job job.toml --out /cluster/ds [--address auto|HOST:PORT]
        [--chunk 8] [--shard i/N|auto] [--retries 3] [--device auto]
        [--blender /path/to/blender] [--local-cpus N]

Ray (``requirements-cluster.txt``) is needed here only: the add-on never imports it. Every
node must see the repository and the output folder at the same paths (a shared file system),
and run a Python with the ``bpy`` module (or give ``--blender``, a Blender binary on every
node). ``--local-cpus N`` starts a private single-node cluster on the loopback interface
instead of joining one (for tests and a single workstation).

Each task runs the batch code on its chunk (``run_batch(only=chunk)``), with the per-sample
claims, so a retried or duplicated task never renders a finished sample again. In the
``bpy`` module, a Ray worker process imports the extension once and keeps the job's scene
between its tasks, so the set-up is paid once per worker process; with ``--blender`` each
task is a Blender process. A task whose samples failed raises and is retried (``--retries``),
as is one whose worker died. When every chunk is done, a last task writes the manifest with
the status read from disk. The last stdout line is a JSON summary; exit 0 when complete,
1 when samples are missing, 2 for an invalid job or arguments.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class ChunkFailed(RuntimeError):
    """Some samples of a chunk failed (retried by Ray)."""


def _extension(root):
    sys.path.insert(0, str(Path(root) / "rendering"))
    from run_cli import load_extension

    return load_extension()


def render_chunk(root, job, out, ids, shard, device, blender):
    """One task: render ``ids`` (those not complete yet) -> a summary dict."""
    t0 = time.perf_counter()
    if blender:
        argv = [blender, "-b", "--factory-startup", "-P", str(Path(root) / "rendering" /
                                                             "run_cli.py"), "--",
                "batch", "--job", job, "--out", out, "--shard", shard, "--no-manifest",
                "--only", *ids]
        if device:
            argv += ["--device", device]
        res = subprocess.run(argv, capture_output=True, text=True)
        rendered = [ln.split()[1].rstrip(":") for ln in res.stdout.splitlines()
                    if ln.startswith("[") and "(Cycles" in ln]
        if res.returncode == 2:
            raise ValueError(res.stderr.strip().splitlines()[-1])
        if res.returncode:
            raise ChunkFailed(f"{ids[0]}..{ids[-1]}: exit {res.returncode}")
        return {"rendered_ids": rendered, "pid": os.getpid(), "setup_seconds": None,
                "seconds": time.perf_counter() - t0}
    ext = _extension(root)
    import importlib

    batch = importlib.import_module(ext.__name__ + ".rendering.batch")
    stats = batch.run_batch(job, out, shard=shard, only=ids, device=device,
                            write_manifests=False, log=lambda m: print(m, flush=True))
    if stats["failed"]:
        raise ChunkFailed(f"{ids[0]}..{ids[-1]}: {stats['failed']} sample(s) failed")
    return {"rendered_ids": stats["rendered_ids"], "pid": os.getpid(),
            "setup_seconds": stats["setup_seconds"], "seconds": time.perf_counter() - t0}


def finish(root, job, out, shard):
    """The last task: write the manifest (status from disk)."""
    ext = _extension(root)
    import importlib

    batch = importlib.import_module(ext.__name__ + ".rendering.batch")
    return batch.finish_manifest(job, out, shard)


def plan(job_path, shard_text, chunk):
    """Validate what can be checked without Blender -> (shard, [chunk of sample ids])."""
    sys.path.insert(0, str(ROOT))
    from nimble_addon import dataset as ds
    from nimble_addon.distributed import shards

    job = ds.load_job(job_path)
    shard = shards.parse_shard(shard_text)
    ids = [ds.sample_id(job, i) for i in shards.shard_indices(job.indices(), shard)]
    return shard, shards.chunks(ids, chunk)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--job", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--address", default="auto", help="Ray cluster: auto or HOST:PORT")
    ap.add_argument("--local-cpus", type=int, default=0,
                    help="start a private loopback cluster with this many CPUs instead")
    ap.add_argument("--chunk", type=int, default=8, help="samples per task")
    ap.add_argument("--shard", default="0/1", help="i/N or auto: render one shard only")
    ap.add_argument("--retries", type=int, default=3, help="retries of a failed task")
    ap.add_argument("--device", default=None, help="Cycles device (default: the job's)")
    ap.add_argument("--gpus-per-task", type=float, default=0.0)
    ap.add_argument("--cpus-per-task", type=float, default=1.0)
    ap.add_argument("--blender", default="", help="run each task in this Blender binary")
    a = ap.parse_args(argv)
    try:
        if a.chunk < 1 or a.retries < 0:
            raise ValueError("--chunk must be >= 1 and --retries >= 0")
        shard, chunks = plan(a.job, a.shard, a.chunk)
    except ValueError as exc:  # JobError and ShardError are ValueErrors
        print(f"ray_batch: error: {exc}", file=sys.stderr)
        return 2
    try:
        import ray
    except ImportError:
        print("ray_batch: error: ray is not installed (pip install -r "
              "requirements-cluster.txt)", file=sys.stderr)
        return 2
    job, out = str(Path(a.job).resolve()), str(Path(a.out).resolve())
    shard_text = f"{shard[0]}/{shard[1]}"
    if a.local_cpus:
        ray.init(num_cpus=a.local_cpus, include_dashboard=False, _node_ip_address="127.0.0.1",
                 object_store_memory=80 * 1024 * 1024, log_to_driver=False)
    else:
        ray.init(address=a.address, log_to_driver=False)
    try:
        task = ray.remote(max_retries=a.retries, retry_exceptions=[ChunkFailed],
                          num_cpus=a.cpus_per_task, num_gpus=a.gpus_per_task)(render_chunk)
        pending = {task.remote(str(ROOT), job, out, c, shard_text, a.device, a.blender): c
                   for c in chunks}
        n_samples = sum(map(len, chunks))
        t0 = time.perf_counter()
        results, done_samples, errors = [], 0, []
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            chunk = pending.pop(ready[0])
            try:
                results.append(ray.get(ready[0]))
            except Exception as exc:  # noqa: BLE001 - a task that failed all its retries
                errors.append(f"{chunk[0]}..{chunk[-1]}: {type(exc).__name__}: "
                              f"{str(exc).strip().splitlines()[-1] if str(exc).strip() else ''}")
            done_samples += len(chunk)
            el = time.perf_counter() - t0
            eta = el / done_samples * (n_samples - done_samples)
            print(f"ray_batch: {len(chunks) - len(pending)}/{len(chunks)} tasks, "
                  f"{done_samples}/{n_samples} samples | elapsed {el:.0f} s | ETA {eta:.0f} s",
                  flush=True)
        last = ray.remote(max_retries=a.retries)(finish)
        manifest = ray.get(last.remote(str(ROOT), job, out, shard_text))
    finally:
        ray.shutdown()
    rendered = [sid for r in results for sid in r["rendered_ids"]]
    summary = {"status": manifest["status"], "samples": n_samples, "tasks": len(chunks),
               "rendered": rendered, "worker_pids": sorted({r["pid"] for r in results}),
               "setup_seconds": [r["setup_seconds"] for r in results], "errors": errors,
               "wall_seconds": round(time.perf_counter() - t0, 2)}
    for e in errors:
        print(f"ray_batch: task failed: {e}", file=sys.stderr)
    print(json.dumps(summary), flush=True)
    return 0 if manifest["status"] == "complete" else 1


if __name__ == "__main__":
    sys.exit(main())
