"""A restricted unpickler for the authors' model files.

A pickle can run arbitrary code while it loads (``find_class`` can return ``os.system``). The
authors' files only hold numpy arrays, numpy scalars and plain containers, so that is all this
unpickler will build; anything else is refused before it is imported, let alone called.
"""

import importlib
import os
import pickle

import numpy as np


class UnsafePickleError(ValueError):
    """The pickle asked for something other than numpy arrays and plain containers."""


# (module, name) pairs a numpy-array pickle needs. numpy 2 writes ``numpy._core``; numpy 1
# writes ``numpy.core``; both are accepted and resolved on whichever numpy is installed.
_NUMPY_ALLOWED = {
    "_reconstruct", "scalar", "_frombuffer", "ndarray", "dtype",
}
_NUMPY_MODULES = {
    "numpy", "numpy.core.multiarray", "numpy._core.multiarray",
    "numpy.core.numeric", "numpy._core.numeric",
}
_PLAIN_ALLOWED = {
    ("collections", "OrderedDict"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "complex"),
    ("builtins", "bytearray"),
    ("builtins", "slice"),
    ("__builtin__", "set"),  # Python 2 pickles
    ("__builtin__", "frozenset"),
    ("_codecs", "encode"),  # how protocol-2 pickles spell bytes; returns bytes, runs nothing
}


def _resolve_numpy(module, name):
    if name in ("ndarray", "dtype"):
        return getattr(np, name)
    for candidate in (module, module.replace("numpy._core", "numpy.core"),
                      module.replace("numpy.core", "numpy._core")):
        try:
            return getattr(importlib.import_module(candidate), name)
        except (ImportError, AttributeError):
            continue
    raise UnsafePickleError(f"numpy has no {module}.{name}")


#: Allowance beyond the file's own size for what unpickling may allocate (bytes).
ALLOCATION_MARGIN = 16 * 2**20


def _shape_bytes(shape, dtype):
    """Bytes an array of ``shape`` and ``dtype`` takes; ValueError for a malformed shape."""
    if isinstance(shape, (int, np.integer)):
        shape = (shape,)
    shape = tuple(shape)
    if len(shape) > 32 or not all(isinstance(n, (int, np.integer)) and n >= 0 for n in shape):
        raise ValueError(f"bad array shape {shape[:8]!r}")
    count = 1
    for n in shape:
        count *= int(n)
    return count * max(np.dtype(dtype).itemsize, 1)


class RestrictedUnpickler(pickle.Unpickler):
    """Builds only numpy arrays/scalars/dtypes and plain Python containers, and allocates at
    most ``budget`` bytes through the constructors that take a size (arrays, bytearrays):
    the data of a genuine file is in the file, so a small file asking for gigabytes is a
    memory bomb."""

    def __init__(self, file, source="<pickle>", budget=None):
        super().__init__(file, encoding="latin1")  # latin1 reads Python 2 numpy pickles too
        self.source = source
        self.budget = budget

    def _spend(self, nbytes, what):
        if self.budget is None:
            return
        if nbytes > self.budget:
            raise UnsafePickleError(
                f"{self.source}: the file asks for {what} of {nbytes} bytes, more than its own "
                f"size allows ({self.budget} bytes left); refusing it (a genuine model file "
                "holds its data)"
            )
        self.budget -= nbytes

    def _capped(self, name, real):
        def ndarray(shape, dtype=float, *args, **kwargs):
            self._spend(_shape_bytes(shape, dtype), "an array")
            return real(shape, dtype, *args, **kwargs)

        def reconstruct(subtype, shape, dtype):
            self._spend(_shape_bytes(shape, dtype), "an array")
            # the subtype argument is the (capped) ndarray this unpickler handed out
            return real(getattr(subtype, "real_class", subtype), shape, dtype)

        def frombuffer(buf, dtype, shape, order):
            self._spend(_shape_bytes(shape, dtype), "an array")
            return real(buf, dtype, shape, order)

        def bytearray_(*args):
            if args and isinstance(args[0], (int, np.integer)):
                self._spend(int(args[0]), "a byte array")
            elif args and hasattr(args[0], "__len__"):
                self._spend(len(args[0]), "a byte array")
            return real(*args)

        ndarray.real_class = real
        return {"ndarray": ndarray, "_reconstruct": reconstruct, "_frombuffer": frombuffer,
                "bytearray": bytearray_}.get(name, real)

    def find_class(self, module, name):
        if module in _NUMPY_MODULES and name in _NUMPY_ALLOWED:
            return self._capped(name, _resolve_numpy(module, name))
        if (module, name) in _PLAIN_ALLOWED:
            return self._capped(name, getattr(
                importlib.import_module(module.replace("__builtin__", "builtins")), name))
        hint = ""
        if module.startswith("torch"):
            hint = " (it holds PyTorch objects; convert them to numpy arrays first)"
        elif module.startswith("scipy"):
            hint = " (it holds SciPy objects; convert them to dense numpy arrays first)"
        raise UnsafePickleError(
            f"{self.source}: the file tried to load '{module}.{name}', which is not a numpy "
            f"array or a plain container{hint}. Refusing to unpickle it, because a pickle can "
            "run code."
        )

    def persistent_load(self, pid):
        raise UnsafePickleError(
            f"{self.source}: the file uses persistent references ({pid!r}), which plain numpy "
            "pickles never do. Refusing to unpickle it."
        )


def _budget_for(path):
    return os.path.getsize(path) + ALLOCATION_MARGIN


def safe_load(path):
    """Load a pickle, or a .npy (a plain array, or a pickled object as ``np.save`` writes a
    dict), that may only contain arrays and plain containers; what unpickling allocates is
    capped at the file's size plus ``ALLOCATION_MARGIN``."""
    path = str(path)
    budget = _budget_for(path)
    with open(path, "rb") as fh:
        head = fh.read(6)
        fh.seek(0)
        try:
            if head == b"\x93NUMPY":
                version = np.lib.format.read_magic(fh)
                shape, _, dtype = np.lib.format._read_array_header(fh, version)
                if dtype != np.dtype(object):
                    if _shape_bytes(shape, dtype) > budget:
                        raise ValueError(f"its header claims {shape} {dtype} elements, more "
                                         "than the file holds")
                    fh.seek(0)
                    return np.lib.format.read_array(fh, allow_pickle=False)
                obj = RestrictedUnpickler(fh, source=path, budget=budget).load()
                return obj.item() if isinstance(obj, np.ndarray) and obj.shape == () else obj
            return RestrictedUnpickler(fh, source=path, budget=budget).load()
        except UnsafePickleError:
            raise
        except Exception as exc:  # noqa: BLE001 - truncated, not a pickle at all, or malformed
            raise ValueError(f"{path}: not a readable pickle ({type(exc).__name__}: "
                             f"{str(exc)[:200]})") from None


def count_elements(value, limit):
    """Number of leaves in nested lists/tuples (an array or scalar counts its size), stopping
    as soon as it exceeds ``limit``: shared references in a pickle can make a few kB of file
    describe gigabytes of nested lists, and converting them would build all of it."""
    total = 0
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, (list, tuple)):
            stack.extend(v)
            total += 0 if v else 1
        elif isinstance(v, np.ndarray):
            total += v.size
        else:
            total += 1
        if total > limit:
            return total
    return total
