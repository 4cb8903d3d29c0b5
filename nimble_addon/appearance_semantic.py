"""Semantic appearance controls (skin tone as Fitzpatrick type, age, sex) regressed to α over
the appearance population (numpy only). The regression ships in
``data/appearance_semantic.json`` (built by ``python -m nimble_addon.build.
appearance_semantic``) and applies only to the model it was fitted to (same diffuse PCA)."""

import json
from pathlib import Path

import numpy as np

from .constants import N_APPEARANCE_PCA

PATH = Path(__file__).resolve().parent / "data" / "appearance_semantic.json"
#: control -> (label, default); the default is the population's middle
CONTROLS = (("fitzpatrick", "Skin Tone (Fitzpatrick I-VI)", 3.5), ("age", "Age (years)", 50.0),
            ("male", "Sex (0 female, 1 male)", 0.5))


class AppearanceRegressor:
    """α = offset + matrix · (fitzpatrick, age, male); ``values_from_alpha`` is the
    least-squares inverse (the α the sliders cannot express is ignored)."""

    def __init__(self, data):
        self.names = tuple(data["names"])
        self.offset = np.asarray(data["offset"], dtype=np.float64)
        self.matrix = np.asarray(data["matrix"], dtype=np.float64)
        self.ranges = {k: tuple(v) for k, v in data["ranges"].items()}
        self.diffuse_std = np.asarray(data["diffuse_std"], dtype=np.float64)
        self.r2 = np.asarray(data.get("r2", []), dtype=np.float64)
        self.population = data.get("population", [])

    def fits(self, model):
        """True when ``model``'s diffuse PCA is the one the regression was fitted to."""
        tex = getattr(model, "textures_space", None) or {}
        if "diffuse" not in tex:
            return False
        std = np.asarray(tex["diffuse"].std[: len(self.diffuse_std)], dtype=np.float64)
        return std.shape == self.diffuse_std.shape and np.allclose(std, self.diffuse_std,
                                                                   rtol=1e-4, atol=1e-6)

    def check(self, values):
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if v.shape != (len(self.names),) or not np.all(np.isfinite(v)):
            raise ValueError(f"appearance controls: expected {len(self.names)} finite numbers "
                             f"({', '.join(self.names)}), got shape {v.shape}")
        lo = np.array([self.ranges[n][0] for n in self.names])
        hi = np.array([self.ranges[n][1] for n in self.names])
        return np.clip(v, lo, hi)

    def alpha(self, values):
        """(3,) control values -> α (10,)."""
        a = self.offset + self.matrix @ self.check(values)
        out = np.zeros(N_APPEARANCE_PCA)
        out[: len(a)] = a
        return out

    def values_from_alpha(self, alpha):
        a = np.asarray(alpha, dtype=np.float64)[: len(self.offset)]
        v = np.linalg.lstsq(self.matrix, a - self.offset, rcond=None)[0]
        return self.check(v)


_CACHE = {}


def load_regressor(path=PATH):
    """The shipped regressor, or None if the file is missing."""
    path = Path(path)
    if path not in _CACHE:
        _CACHE[path] = AppearanceRegressor(json.loads(path.read_text())) if path.is_file() \
            else None
    return _CACHE[path]
