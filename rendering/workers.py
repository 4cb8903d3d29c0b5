"""Several worker processes on one machine over one batch folder: ``--workers N`` (CPU) and
``--gpus all|0,1,...`` (one process per GPU, each seeing only its GPU).

Every worker runs the same ``batch`` command on the same shard; the per-sample claims
(``nimble_addon.distributed.claims``) give each sample to one of them, and the last one to
finish writes the manifest with the status read from disk. A worker is started as the same
program that runs this one: the Blender binary (``-b -P rendering/run_cli.py --``), or the
Python of the ``bpy`` module (``rendering/run_cli.py``).
"""

import os
import subprocess
import sys
from pathlib import Path

import bpy

RUN_CLI = Path(__file__).resolve().with_name("run_cli.py")


def worker_command(argv):
    """The command line that runs ``cli_main(argv)`` in a fresh process."""
    if bpy.app.binary_path and Path(bpy.app.binary_path).name.lower().startswith("blender"):
        return [bpy.app.binary_path, "-b", "--factory-startup", "-P", str(RUN_CLI), "--",
                *argv]
    return [sys.executable, str(RUN_CLI), *argv]


def run_workers(argv, environments, log=print):
    """Run ``cli_main(argv)`` once per environment, concurrently; wait for all. Returns the
    exit codes (one per worker). Their output goes to this process's stdout and stderr."""
    cmd = worker_command(argv)
    procs = []
    for k, extra in enumerate(environments):
        env = dict(os.environ, **extra, NIMBLE_WORKER=str(k))
        log(f"nimble batch: worker {k}: {' '.join(f'{a}={b}' for a, b in extra.items()) or 'CPU'}")
        procs.append(subprocess.Popen(cmd, env=env))
    try:
        codes = [p.wait() for p in procs]
    except BaseException:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            p.wait()
        raise
    return codes
