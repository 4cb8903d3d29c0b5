"""Component slider labels of a hand's model (cached; see ``nimble_addon.component_labels``)."""

from ..nimble_addon import component_labels as core
from .models import get_model

_CACHE = {}


def component_labels(arm, what):
    """[str] labels of θ / β / α for the hand's model; [] if the model cannot be loaded."""
    try:
        model = get_model(arm.nimble.model_path)
    except Exception:  # noqa: BLE001 - the panel shows "Component N" then
        return []
    key = (id(model), what)
    hit = _CACHE.get(key)
    if hit is None or hit[0] is not model:
        try:
            labels = core.component_labels(model, what)
        except Exception:  # noqa: BLE001
            labels = []
        hit = _CACHE[key] = (model, labels)
    return hit[1]
