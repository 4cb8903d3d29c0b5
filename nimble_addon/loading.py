"""``load_model``: one entry point for the packaged model and the authors' files."""

from pathlib import Path

from .formats.official import MODEL_FILE, load_official
from .formats.packaged import file_stamp, is_packaged_file, load_packaged

#: Where the packaged model ships inside the add-on.
PACKAGED_MODEL_PATH = Path(__file__).resolve().parent / "data" / "nimble_model.npz"


class ModelCache:
    """``derive(model)`` for each model path, loaded once and loaded again when the file
    (or folder) changes. ``path`` keys should be resolved, absolute paths."""

    def __init__(self, derive=lambda model: model):
        self.derive = derive
        self._entries = {}

    def get(self, path):
        stamp = file_stamp(path)
        hit = self._entries.get(path)
        if hit is not None and hit[0] == stamp:
            return hit[1]
        value = self.derive(load_model(path))
        self._entries[path] = (stamp, value)
        return value

    def clear(self):
        self._entries.clear()


class ModelNotFoundError(FileNotFoundError):
    """No model at the given path (or the packaged model is not built)."""


def load_model(path=None):
    """Load a NIMBLE model.

    path None (or "") -> the packaged model shipped with the add-on;
    a packaged ``.npz`` file -> that model;
    a folder holding the authors' NIMBLE_DICT_9137.pkl [+ NIMBLE_TEX_DICT.pkl], or the path of
    that .pkl -> the authors' model (geometry only if the texture file is missing).
    """
    if path is None or str(path) == "":
        if not PACKAGED_MODEL_PATH.is_file():
            raise ModelNotFoundError(
                f"the packaged NIMBLE model is not built yet (expected {PACKAGED_MODEL_PATH}). "
                "Build it with `python -m nimble_addon.build`, or pass the folder that holds "
                f"the authors' {MODEL_FILE}."
            )
        return load_packaged(PACKAGED_MODEL_PATH)
    path = Path(path).expanduser()
    if not path.exists():
        raise ModelNotFoundError(f"{path}: no such file or folder")
    if path.is_dir():
        return load_official(path)
    if is_packaged_file(path):
        return load_packaged(path)
    if path.suffix.lower() in (".pkl", ".pickle", ".npy"):
        return load_official(path)
    raise ValueError(
        f"{path}: not a NIMBLE model (expected a packaged .npz, or the authors' {MODEL_FILE} "
        "or its folder)"
    )
