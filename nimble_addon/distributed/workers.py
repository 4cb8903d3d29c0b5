"""The bpy-free side of several worker processes over one batch folder: what each worker is
told (its command line, its GPU visibility, its CPU threads), how its output stays whole
lines, and what the folder says once they are done (the status and the samples rendered,
read from disk; a claimed stem's temporaries)."""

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


def complete_on_disk(out, digest, ids):
    """The ids of ``ids`` whose sample is complete in folder ``out`` (of the job ``digest``)."""
    from ..dataset import sample_complete

    return {sid for sid in ids if sample_complete(out, sid, digest)}


#: The ids a workers report names before it abbreviates.
REPORT_IDS = 20


def workers_report(ids, before, after):
    """What the workers did, read from the folder rather than from their output: the samples
    of ``ids`` complete ``after`` them that were not ``before`` (sets of ids), and how many
    are still missing."""
    rendered = [sid for sid in ids if sid in after and sid not in before]
    missing = [sid for sid in ids if sid not in after]
    shown = ", ".join(rendered[:REPORT_IDS]) + (", ..." if len(rendered) > REPORT_IDS else "")
    return (f"{'complete' if not missing else 'incomplete'}: rendered {len(rendered)} "
            f"sample(s) [{shown}], {len(before & set(ids))} complete before, "
            f"{len(missing)} missing" + (f" (first {missing[0]})" if missing else ""))


def whole_line_output():
    """Make ``sys.stdout`` and ``sys.stderr`` write each line with one system call (line
    buffered). Worker processes share their parent's stdout; an unbuffered stream
    (``python -u``, ``PYTHONUNBUFFERED``) writes a printed line and its newline in two calls,
    and another worker's line landing between them ends up in the middle of this one. One
    call of at most PIPE_BUF bytes (4096 on Linux) is never split."""
    import io
    import sys

    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if not isinstance(stream, io.TextIOWrapper):
            continue  # replaced by a host (a capture, Blender's console): left alone
        if isinstance(stream.buffer, io.BufferedWriter):
            stream.reconfigure(line_buffering=True, write_through=False)
        elif isinstance(stream.buffer, io.FileIO):  # unbuffered: give it a buffer
            stream.flush()
            setattr(sys, name, open(stream.fileno(), "w", buffering=1, closefd=False,
                                    encoding=stream.encoding, errors=stream.errors))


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
