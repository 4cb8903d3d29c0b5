"""Checks of the model's inputs (numpy only): one hand's parameters or a batch of them, with a
``ValueError`` naming the argument for anything else."""

import numpy as np


def one_hand_vector(name, value, length):
    """Validate the parameters of one hand: ``length`` finite numbers -> float64 (length,)."""
    arr = parameter_batch(name, value, length)
    if arr is None or arr.shape[0] != 1:
        raise ValueError(f"{name}: expected {length} numbers for one hand, got shape "
                         f"{np.shape(value)}")
    return arr[0]


def parameter_batch(name, value, length, dims=(1, 2)):
    """Validate one forward argument; returns float64 (B, length) (or (B, 20, 3) for pose_aa).

    Only real numbers are accepted: booleans, complex numbers and strings (even numeric
    ones) are refused rather than silently converted."""
    if value is None:
        return None
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected numbers, got {type(value).__name__} ({exc})") from None
    if raw.dtype.kind not in "iuf":
        kind = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes",
                "O": "objects"}.get(raw.dtype.kind, str(raw.dtype))
        raise ValueError(f"{name}: expected real numbers, got {kind}")
    arr = raw.astype(np.float64)
    item_shape = (length,) if isinstance(length, int) else tuple(length)
    if arr.shape == item_shape:
        arr = arr[None]
    elif not (arr.ndim == len(item_shape) + 1 and arr.shape[1:] == item_shape):
        raise ValueError(
            f"{name}: expected shape {item_shape} for one hand or "
            f"(B, {', '.join(map(str, item_shape))})"
            f" for a batch, got {arr.shape}"
        )
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: the batch is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr
