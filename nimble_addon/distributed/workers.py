"""The bpy-free side of several worker processes over one batch folder: what each worker is
told (its command line, its GPU visibility, its CPU threads) and what the folder says once
they are done (the status read from disk, a claimed stem's temporaries)."""

import os
from pathlib import Path

#: The variable that restricts a process to some GPUs of a back-end, and its value for GPU k.
VISIBILITY = {
    "optix": ("CUDA_VISIBLE_DEVICES", "{k}"),
    "cuda": ("CUDA_VISIBLE_DEVICES", "{k}"),
    "hip": ("HIP_VISIBLE_DEVICES", "{k}"),
    "oneapi": ("ONEAPI_DEVICE_SELECTOR", "level_zero:{k}"),
}


def visibility_env(backend, k):
    """The environment entry that shows a worker only GPU ``k`` of ``backend``."""
    var, value = VISIBILITY[backend]
    return {var: value.format(k=k)}


def worker_environments(n_workers=1, backend="cpu", gpus=None):
    """One environment update per worker: GPU visibility for ``gpus`` (a list of numbers),
    else ``n_workers`` CPU workers (no change)."""
    if gpus:
        return [visibility_env(backend, k) for k in gpus]
    return [{} for _ in range(n_workers)]


def cpu_threads(n_workers):
    """Cycles threads per CPU worker: the cores split evenly (at least one each)."""
    return max(1, (os.cpu_count() or 1) // max(1, n_workers))


def worker_argv(a, shard, device, threads):
    """The ``batch`` arguments of one worker from the parsed ``batch`` arguments ``a``."""
    argv = ["batch", "--job", a.job, "--out", a.out, "--shard", f"{shard[0]}/{shard[1]}",
            "--device", device, "--threads", str(threads)]
    if a.model is not None:
        argv += ["--model", a.model]
    if a.builder:
        argv += ["--builder", a.builder]
    if a.only:
        argv += ["--only", *a.only]
    return argv


def status_on_disk(out, digest, ids):
    """"complete" when every sample of ``ids`` is complete in ``out`` (of the job with
    ``digest``), else "incomplete"."""
    from ..dataset import sample_complete

    return "complete" if all(sample_complete(out, sid, digest) for sid in ids) \
        else "incomplete"


def remove_temps_of(out, stem):
    """Delete every temporary of ``stem`` (a sample id or a manifest's stem), whoever wrote
    it: called under the claim on it, so no live worker is writing them."""
    from ..dataset import temp_names

    for name in temp_names(out):
        if name.startswith(f".{stem}.") and ".tmp" in name and \
                not name.startswith(f".{stem}.shard"):  # manifest.json vs manifest.shard*
            Path(out, name).unlink(missing_ok=True)
