"""Semantic appearance sliders (skin tone, age, sex) -> α through the shipped population
regression (``nimble_addon.appearance_semantic``), for hands of the model it was fitted to."""

import numpy as np

from ..nimble_addon.appearance_semantic import load_regressor
from .models import get_model
from .params import set_hand_params


def regressor_for(arm):
    """The regressor if it applies to the hand's model, else None."""
    reg = load_regressor()
    if reg is None:
        return None
    try:
        model = get_model(arm.nimble.model_path)
    except Exception:  # noqa: BLE001
        return None
    return reg if reg.fits(model) else None


def on_controls_changed(arm):
    """``appearance_controls`` update: set α from the sliders."""
    if arm.nimble.suppress_updates:
        return
    reg = regressor_for(arm)
    if reg is None:
        return
    set_hand_params(arm, alpha=np.clip(reg.alpha(arm.nimble.appearance_controls), -10, 10),
                    update=False)


def sync_from_alpha(arm):
    """Show the sliders' least-squares values for the hand's α (after Random, Reset, ...)."""
    reg = regressor_for(arm)
    if reg is None:
        return
    props = arm.nimble
    was = props.suppress_updates
    props.suppress_updates = True
    try:
        props.appearance_controls = reg.values_from_alpha(np.array(props.alpha)).tolist()
    finally:
        props.suppress_updates = was
