"""Fine hair on the hand's skin: a hair particle system rendered by Cycles as curves.

``add_hair(skin, model, alpha)`` gives a skin object (rig or mesh builder) a vertex group
``nimble_hair`` with the core's growth weights (``nimble_addon.hair.hair_density``: the dorsum
and the proximal phalanges, none on the palm or the nails), and a hair particle system that
emits from it: sparse (``HAIR_PER_CM2``), short (1-4 mm), thin (0.03 mm at the root), lying
at a low angle to the skin, in a Principled Hair BSDF whose melanin follows the skin type of
α. The strands are regrown from the evaluated skin at every evaluation, so they follow the
pose of either builder. ``remove_hair`` takes all of it away again; ``set_hair`` is the
armature property's toggle (``armature.nimble.hair``).
"""

import bpy
import numpy as np

from ..nimble_addon import hair as core
from ..nimble_addon.constants import MM_TO_BLENDER
from ..rig.models import get_model
from ..rig.nodes import node_tree
from ..rig.util import hand_meshes

HAIR_GROUP = "nimble_hair"
HAIR_MODIFIER = "NIMBLE hair"


def hair_system(skin):
    """The skin object's hair particle modifier, or None."""
    return skin.modifiers.get(HAIR_MODIFIER)


def has_hair(skin):
    return hair_system(skin) is not None


def _hair_material(name):
    mat = bpy.data.materials.new(name)
    nt = node_tree(mat)
    nt.nodes.clear()
    bsdf = nt.nodes.new("ShaderNodeBsdfHairPrincipled")
    bsdf.name = "hair"
    bsdf.parametrization = "MELANIN"
    bsdf.inputs["Roughness"].default_value = 0.3
    bsdf.inputs["Radial Roughness"].default_value = 0.4
    bsdf.inputs["Random Color"].default_value = 0.2
    bsdf.inputs["Random Roughness"].default_value = 0.2
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    return mat


def _set_weights(skin, density):
    vg = skin.vertex_groups.get(HAIR_GROUP) or skin.vertex_groups.new(name=HAIR_GROUP)
    vg.remove(list(range(len(skin.data.vertices))))
    for level in np.unique(np.round(density[density > 1e-3], 3)):
        idx = np.nonzero(np.abs(density - level) < 5e-4)[0]
        vg.add(idx.tolist(), float(level), "REPLACE")
    return vg


def add_hair(skin, model, alpha=None, seed=0, per_cm2=core.HAIR_PER_CM2):
    """Give ``skin`` (the hand's skin object, vertices in the model's skin order) its fine hair;
    ``alpha`` (10,) sets the colour (None: the mean appearance). Returns the particle modifier.
    A second call replaces the first."""
    remove_hair(skin)
    density = core.hair_density(model)
    if len(density) != len(skin.data.vertices):
        raise ValueError(f"{skin.name}: {len(skin.data.vertices)} vertices, the model's skin "
                         f"has {len(density)}")
    _set_weights(skin, density)
    mod = skin.modifiers.new(HAIR_MODIFIER, "PARTICLE_SYSTEM")
    psys = mod.particle_system
    psys.name = HAIR_MODIFIER
    psys.seed = int(seed)
    psys.vertex_group_density = HAIR_GROUP
    ps = psys.settings
    ps.name = f"{skin.name} hair"
    ps.type = "HAIR"
    ps.count = core.hair_count(model, density, per_cm2)
    ps.emit_from = "FACE"
    ps.distribution = "RAND"
    ps.use_even_distribution = True
    ps.use_regrow_hair = True  # regrown from the posed skin at every evaluation
    ps.hair_step = 3
    ps.display_step = 2
    ps.render_step = 2
    ps.use_advanced_hair = True
    # A new strand runs along 4 x its emission velocity: normal, tangent and random parts, so
    # that it lies at ~20° to the skin; the random part spreads the lengths over about
    # 0.7-1.3 x the typical length, and the render's length randomness shortens some further
    # (``hair_length`` would only rescale the normal part).
    lo, hi = core.HAIR_LENGTH_MM
    normal, tangent, jitter = 0.35, 1.0, 0.3
    typical_mm = 0.7 * hi
    scale = typical_mm * MM_TO_BLENDER / (4.0 * float(np.hypot(normal, tangent)))
    ps.normal_factor = normal * scale
    ps.tangent_factor = tangent * scale
    ps.tangent_phase = 0.1
    ps.factor_random = jitter * scale
    ps.length_random = 1.0 - lo / (0.7 * typical_mm)
    ps.child_type = "NONE"
    ps.root_radius = 1.0
    ps.tip_radius = 0.35
    ps.radius_scale = core.HAIR_DIAMETER_MM * MM_TO_BLENDER
    mat = _hair_material(f"{skin.name} hair")
    skin.data.materials.append(mat)
    ps.material = len(skin.data.materials)  # 1-based slot
    set_hair_alpha(skin, model, np.zeros(10) if alpha is None else alpha)
    return mod


def hair_material(skin):
    mod = hair_system(skin)
    if mod is None:
        return None
    i = mod.particle_system.settings.material - 1
    mats = skin.data.materials
    return mats[i] if 0 <= i < len(mats) else None


def set_hair_alpha(skin, model, alpha):
    """Colour the hair for appearance ``alpha`` (its skin type); no-op without hair."""
    mat = hair_material(skin)
    if mat is None:
        return None
    melanin, redness = core.hair_colour(model, alpha)
    bsdf = mat.node_tree.nodes["hair"]
    bsdf.inputs["Melanin"].default_value = melanin
    bsdf.inputs["Melanin Redness"].default_value = redness
    return melanin


def remove_hair(skin):
    """Take the hair (modifier, settings, material slot, vertex group) off ``skin``."""
    mod = hair_system(skin)
    if mod is not None:
        ps = mod.particle_system.settings
        mat = hair_material(skin)
        skin.modifiers.remove(mod)
        if ps.users == 0:
            bpy.data.particles.remove(ps)
        if mat is not None:
            mats = skin.data.materials
            mats.pop(index=list(mats).index(mat))
            if mat.users == 0:
                bpy.data.materials.remove(mat)
    vg = skin.vertex_groups.get(HAIR_GROUP)
    if vg is not None:
        skin.vertex_groups.remove(vg)


def set_hair(armature, on):
    """The ``nimble.hair`` toggle of a rig hand: add or remove its skin's hair."""
    skin = hand_meshes(armature).get("skin")
    if skin is None:
        return
    if not on:
        remove_hair(skin)
        return
    model = get_model(armature.nimble.model_path)
    add_hair(skin, model, np.asarray(armature.nimble.alpha, dtype=np.float64))
