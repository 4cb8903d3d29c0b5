"""Cycles render devices: ``--device auto|cpu|optix|cuda|hip|oneapi|metal`` and the job key
``device``.

``auto`` takes the first back-end of ``AUTO_ORDER`` with a device and falls back to the CPU
with a message; an explicit back-end without a device is a ``DeviceError`` (exit 2) before
anything renders. Device visibility for one-worker-per-GPU runs (``--gpus``) is set through
each back-end's environment variable, read by the driver when the worker process starts.
"""

import bpy

from ..nimble_addon.dataset import DEVICE_CHOICES
from ..nimble_addon.distributed.workers import VISIBILITY
#: Preferred GPU back-ends, best first (OptiX and CUDA drive the same NVIDIA GPUs).
AUTO_ORDER = ("optix", "cuda", "hip", "oneapi", "metal")
class DeviceError(ValueError):
    """The requested device is not available; the message names what is."""


def _prefs():
    return bpy.context.preferences.addons["cycles"].preferences


def available():
    """{back-end: [device names]} of the GPU back-ends with at least one device here."""
    prefs = _prefs()
    prefs.refresh_devices()
    known = {t[0] for t in prefs.get_device_types(bpy.context)}
    out = {}
    for backend in AUTO_ORDER:
        if backend.upper() not in known:
            continue
        names = [d.name for d in prefs.devices if d.type == backend.upper()]
        if names:
            out[backend] = names
    return out


def resolve(choice, log=print):
    """The back-end to render on for ``choice`` -> "cpu" or a key of AUTO_ORDER.
    DeviceError when an explicit GPU back-end has no device."""
    choice = (choice or "auto").lower()
    if choice not in DEVICE_CHOICES:
        raise DeviceError(f"--device: expected one of {list(DEVICE_CHOICES)}, got {choice!r}")
    if choice == "cpu":
        return "cpu"
    have = available()
    if choice == "auto":
        for backend in AUTO_ORDER:
            if backend in have:
                return backend
        log("nimble render: device auto: no GPU back-end has a device here; rendering on "
            "the CPU")
        return "cpu"
    if choice not in have:
        listing = ", ".join(f"{b} ({', '.join(n)})" for b, n in have.items()) or "none"
        raise DeviceError(f"device {choice!r}: no {choice.upper()} device available here "
                          f"(GPU back-ends with devices: {listing}); use --device auto or cpu")
    return choice


def apply(scene, backend):
    """Render ``scene`` on ``backend`` ("cpu" or a GPU back-end, all its devices)."""
    if backend == "cpu":
        scene.cycles.device = "CPU"
        return
    prefs = _prefs()
    prefs.compute_device_type = backend.upper()
    prefs.refresh_devices()
    for d in prefs.devices:
        d.use = d.type == backend.upper()
    scene.cycles.device = "GPU"


def gpu_ids(spec, backend):
    """The GPU numbers of ``--gpus all|0,1,...`` for ``backend`` -> [int]. DeviceError."""
    if backend not in VISIBILITY:
        raise DeviceError(f"--gpus: needs a GPU back-end with per-process visibility "
                          f"({', '.join(VISIBILITY)}), got device {backend!r}")
    count = len(available().get(backend, []))
    if spec == "all":
        ids = list(range(count))
    else:
        try:
            ids = [int(x) for x in str(spec).split(",") if x.strip() != ""]
        except ValueError:
            raise DeviceError(f"--gpus: expected all or GPU numbers such as 0,1, got "
                              f"{spec!r}") from None
        if len(set(ids)) != len(ids):
            raise DeviceError(f"--gpus: {spec!r} names a GPU twice")
    bad = [k for k in ids if not 0 <= k < count]
    if not ids or bad:
        raise DeviceError(f"--gpus {spec}: this machine has {count} {backend.upper()} "
                          f"device(s) (numbers 0..{count - 1})")
    return ids
