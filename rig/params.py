"""Parameters of a hand (``armature.nimble``): what the pose, shape, measurement, corrective
and collision property updates do, and ``set_hand_params`` for scripts. (The α and wrinkle
updates call ``rendering`` from ``panels/properties.py``.)"""

import numpy as np

import bpy

from ..nimble_addon.constants import N_APPEARANCE_PCA, N_POSE_PCA, N_SHAPE_PCA
from ..nimble_addon.parameters import one_hand_vector
from . import pose as pose_mod
from . import shape as shape_mod
from .collision import MODIFIER_NAME as COLLISION_MODIFIER
from .forearm import forearm_of
from .models import get_model
from .util import hand_meshes, tag_hand


# --------------------------------------------------------------------------- callbacks
def on_pose_changed(arm):
    """θ or root rotation changed: pose the bones."""
    if arm.nimble.suppress_updates:
        return
    try:
        pose_mod.apply_theta(arm)
    except Exception as exc:  # noqa: BLE001 - an update callback must not raise
        print(f"NIMBLE: {arm.name}: could not apply the pose: {exc}")
    tag_hand(arm)


def on_shape_changed(arm):
    """β changed: the shape keys follow by drivers; move the rest joints; sync semantics."""
    if arm.nimble.suppress_updates:
        return
    try:
        shape_mod.update_rest_joints(arm)
    except Exception as exc:  # noqa: BLE001
        print(f"NIMBLE: {arm.name}: could not move the joints: {exc}")
    shape_mod.sync_semantic_from_beta(arm)
    tag_hand(arm)


def on_correctives_changed(arm):
    mute = not arm.nimble.use_correctives
    for obj in [*hand_meshes(arm).values(), forearm_of(arm)]:
        if obj is None:
            continue
        key = obj.data.shape_keys
        if key is None:
            continue
        for kb in key.key_blocks:
            if kb.name.startswith("pose_"):
                kb.mute = mute
    tag_hand(arm, meshes=True)


def on_collision_changed(arm):
    props = arm.nimble
    skin = hand_meshes(arm).get("skin")
    mod = None if skin is None else skin.modifiers.get(COLLISION_MODIFIER)
    if mod is not None:
        mod.show_render = props.use_collision
        mod.show_viewport = props.use_collision and props.collision_in_viewport
    tag_hand(arm, meshes=True)


def on_semantic_changed(arm):
    """The measurement sliders changed: set β through the model's regressor."""
    if arm.nimble.suppress_updates:
        return
    names = shape_mod.semantic_names(arm)
    if not names:
        return
    model = get_model(arm.nimble.model_path)
    set_hand_params(arm, beta=model.beta_from_semantic(arm.nimble.semantic[: len(names)]))


# --------------------------------------------------------------------------- scripts
def set_hand_params(arm, theta=None, beta=None, alpha=None, root_rotation=None, update=True):
    """Set any of θ (30), β (20), α (10) and the root rotation (3, axis-angle, model frame) of
    a hand, pose / reshape it once, and (with ``update``) evaluate the depsgraph so evaluated
    geometry reflects the values (headless too)."""
    props = arm.nimble
    was = props.suppress_updates
    props.suppress_updates = True
    try:
        if theta is not None:
            props.theta = one_hand_vector("theta", theta, N_POSE_PCA).tolist()
        if root_rotation is not None:
            props.root_rotation = one_hand_vector("root_rotation", root_rotation, 3).tolist()
        if beta is not None:
            props.beta = one_hand_vector("beta", beta, N_SHAPE_PCA).tolist()
        if alpha is not None:
            props.alpha = one_hand_vector("alpha", alpha, N_APPEARANCE_PCA).tolist()
    finally:
        props.suppress_updates = was
    if not was:
        if theta is not None or root_rotation is not None:
            on_pose_changed(arm)
        if beta is not None:
            on_shape_changed(arm)
        if alpha is not None:
            # re-assigned so that the α property's own update (panels/properties.py) rewrites
            # the skin material: the rig does not depend on the rendering code
            props.alpha = props.alpha[:]
    tag_hand(arm)
    if update:
        bpy.context.view_layer.update()


def reset(arm, what=("pose", "shape", "appearance")):
    kw = {}
    if "pose" in what:
        kw.update(theta=np.zeros(N_POSE_PCA), root_rotation=np.zeros(3))
    if "shape" in what:
        kw["beta"] = np.zeros(N_SHAPE_PCA)
    if "appearance" in what:
        kw["alpha"] = np.zeros(N_APPEARANCE_PCA)
    set_hand_params(arm, **kw)


def randomize(arm, what, spread=1.0, seed=None):
    """Draw θ, β or α from the (normalized, standard-normal) prior times ``spread``."""
    rng = np.random.default_rng(seed)
    kw = {}
    if "pose" in what:
        kw["theta"] = rng.normal(size=N_POSE_PCA) * spread
    if "shape" in what:
        kw["beta"] = np.clip(rng.normal(size=N_SHAPE_PCA) * spread, -5, 5)
    if "appearance" in what:
        kw["alpha"] = np.clip(rng.normal(size=N_APPEARANCE_PCA) * spread, -5, 5)
    set_hand_params(arm, **kw)


def evaluated_vertices(arm, depsgraph=None):
    """{tissue: (nimble_vertex (n,), evaluated Blender-space coordinates (n, 3))}."""
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    out = {}
    for tissue, obj in hand_meshes(arm).items():
        ev = obj.evaluated_get(depsgraph)
        me = ev.to_mesh()
        try:
            n = len(me.vertices)
            co = np.empty(3 * n, dtype=np.float32)
            me.vertices.foreach_get("co", co)
            idx = np.empty(n, dtype=np.int32)
            me.attributes["nimble_vertex"].data.foreach_get("value", idx)
            mw = np.array(ev.matrix_world)
            co = co.reshape(-1, 3).astype(np.float64) @ mw[:3, :3].T + mw[:3, 3]
        finally:
            ev.to_mesh_clear()
        out[tissue] = (idx, co)
    return out


__all__ = ["set_hand_params", "reset", "randomize", "evaluated_vertices"]
