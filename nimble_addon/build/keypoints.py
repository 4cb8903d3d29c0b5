"""``python -m nimble_addon.build.keypoints [MODEL]``: fit the "dataset21" keypoint regressor of
the packaged model and write it beside it (``nimble_addon/data/keypoints_dataset21.npz``, a few
kB), so that loading the add-on never fits it. ``assemble.main`` calls ``write_regressor``
after writing the model. See ``nimble_addon/keypoints.py`` for the definition."""

import sys

import numpy as np

from .. import keypoints as kp


def write_regressor(model, path=kp.PACKAGED_REGRESSOR_PATH):
    """Fit the regressor of ``model`` and write it to ``path``; returns a small report."""
    reg = kp.fit_dataset21(model)
    kp.save_regressor(model, reg, path)
    back = kp.load_regressor(model, path)
    if back is None or not np.allclose(back, reg, rtol=0, atol=1e-12):
        raise RuntimeError(f"{path}: the written regressor does not read back")
    return {"path": str(path), "nonzeros": int(np.count_nonzero(reg)),
            "bytes": path.stat().st_size}


def main(argv=None):
    from ..loading import load_model

    argv = sys.argv[1:] if argv is None else argv
    model = load_model(argv[0] if argv else None)
    print(write_regressor(model))
    return 0


if __name__ == "__main__":
    sys.exit(main())
