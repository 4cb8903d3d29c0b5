"""Semantic pose controls on the bpy side: the control matrix of a hand's model (cached) and
the controls' effect on the bones (see ``nimble_addon.pose_controls``)."""

import numpy as np

from ..nimble_addon.constants import N_SHAPE_PCA
from ..nimble_addon.pose_controls import control_matrix
from .models import get_model

_MATRICES = {}


def control_matrix_for(arm):
    """(N_CONTROLS, 20, 3) control axes of the hand's model, from its β = 0 rest joints (the
    bones' rest orientations do not depend on β)."""
    model = get_model(arm.nimble.model_path)
    key = id(model)
    cached = _MATRICES.get(key)
    if cached is None or cached[0] is not model:
        cached = (model, control_matrix(model.rest_joints(np.zeros(N_SHAPE_PCA))[0]))
        if len(_MATRICES) > 4:
            _MATRICES.clear()
        _MATRICES[key] = cached
    return cached[1]
