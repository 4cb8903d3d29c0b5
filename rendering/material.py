"""Tissue materials for Cycles: the PCA-textured skin (live α), bone and muscle, and the
x-ray / cutaway views. See docs/RENDERING.md.

Skin (one material per hand, ``mat["nimble_skin"] = True``):

- Each PCA map m in (diffuse, normal, spec) is two images: ``<hand> m mean`` (the full-size
  mean, static, 8-bit) and ``<hand> m delta`` (Σ_k basis_k std_k α_k at the basis' resolution,
  rewritten with numpy when α changes). Both are Non-Color float images with Linear interpolation
  and EXTEND edges, so Blender's sampler does exactly ``model.upsample_bilinear``; a Mix (Add,
  clamped) node forms ``clip(mean + upsample(delta), 0, 1)`` = ``model.textures(alpha)``.
- Base Color <- the diffuse sum, decoded from sRGB to linear by the node group
  ``NIMBLE sRGB to Linear`` (the map holds sRGB-encoded values; decoding after the sum is exact,
  which tagging the mean image as sRGB would not be).
- Normal <- Normal Map (tangent space, the skin UV map) <- the normal sum (Non-Color).
- Specular IOR Level <- spec x ``spec_gain``; Roughness <- a Map Range of spec
  (spec 0 -> 0.6, 1 -> 0.2): shinier where the map says so (nail plates ~0.22, oily
  fingertips ~0.4, dry dorsum ~0.5).
- Subsurface: random walk (skin), weight 1, IOR 1.4; radius per channel is the measured
  reduced mean free path 1 / (σa + σs') of Jensen et al. 2001 ("A Practical Model for Subsurface
  Light Transport", SIGGRAPH 2001, measured skin1: σs' = (0.74, 0.88, 1.01) /mm,
  σa = (0.032, 0.17, 0.48) /mm) = (1.30, 0.95, 0.67) mm. Cycles' random walk reads the radius
  as that mean free path (it sets σt' = 1 / radius and the albedo from the base colour).
  The hand is built in metres, so Subsurface Scale = 0.001 (m per mm).
- View modes, through a Mix Shader with a Transparent BSDF: "xray" (the skin fades to
  transparent except at grazing angles, showing muscles and bones inside) and "cutaway"
  (everything on the +z side of the "NIMBLE Cut Plane" empty is cut away).
"""

import time

import numpy as np

import bpy

from ..nimble_addon.colour import skin_mean_free_path_mm, srgb_to_linear
from ..nimble_addon.constants import (
    MM_TO_BLENDER,
    MUSCLE_GROUP_NAMES,
    N_APPEARANCE_PCA,
    TEXTURE_MAPS,
)
from ..nimble_addon import pass_index as pidx
from ..nimble_addon.texture_pixels import delta_pixels, rgba_basis, to_blender_pixels
from ..rig import hand
from ..rig.models import get_model
from ..rig.nodes import new_node as _node
from ..rig.nodes import node_tree
from ..rig.util import hand_meshes
from . import hair as rhair

SKIN_IOR = 1.4
FALLBACK_SKIN_SRGB = (0.80, 0.60, 0.50)  # when the model has no appearance space
CUT_PLANE_NAME = "NIMBLE Cut Plane"

VIEW_MODES = ("skin", "xray", "cutaway")
#: Material pass index of the skin (the Material Index pass; ``nimble_addon.pass_index``).
SKIN_PASS_INDEX = pidx.SKIN_MATERIAL


# --------------------------------------------------------------------------- node helpers
def _mix_add(nt, a_socket, b_socket, name, location):
    mix = _node(nt, "ShaderNodeMix", name, location, data_type="RGBA", blend_type="ADD",
                clamp_result=True)
    mix.inputs["Factor"].default_value = 1.0
    nt.links.new(a_socket, mix.inputs[6])  # A (colour)
    nt.links.new(b_socket, mix.inputs[7])  # B (colour)
    return mix


def srgb_to_linear_group():
    """Node group 'NIMBLE sRGB to Linear' (Color -> Color): the exact sRGB decoding curve."""
    name = "NIMBLE sRGB to Linear"
    g = bpy.data.node_groups.get(name)
    if g is not None:
        return g
    g = bpy.data.node_groups.new(name, "ShaderNodeTree")
    g.interface.new_socket("Color", in_out="INPUT", socket_type="NodeSocketColor")
    g.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    gin = _node(g, "NodeGroupInput", location=(-800, 0))
    gout = _node(g, "NodeGroupOutput", location=(600, 0))
    sep = _node(g, "ShaderNodeSeparateColor", location=(-600, 0))
    comb = _node(g, "ShaderNodeCombineColor", location=(400, 0))
    g.links.new(gin.outputs[0], sep.inputs[0])
    for i in range(3):
        y = 250 - 250 * i
        c = sep.outputs[i]
        low = _node(g, "ShaderNodeMath", location=(-350, y + 60), operation="DIVIDE")
        g.links.new(c, low.inputs[0])
        low.inputs[1].default_value = 12.92
        lin = _node(g, "ShaderNodeMath", location=(-350, y - 60), operation="MULTIPLY_ADD")
        g.links.new(c, lin.inputs[0])
        lin.inputs[1].default_value = 1.0 / 1.055
        lin.inputs[2].default_value = 0.055 / 1.055
        powr = _node(g, "ShaderNodeMath", location=(-150, y - 60), operation="POWER")
        g.links.new(lin.outputs[0], powr.inputs[0])
        powr.inputs[1].default_value = 2.4
        gt = _node(g, "ShaderNodeMath", location=(-150, y + 60), operation="GREATER_THAN")
        g.links.new(c, gt.inputs[0])
        gt.inputs[1].default_value = 0.04045
        mix = _node(g, "ShaderNodeMix", location=(100, y), data_type="FLOAT")
        g.links.new(gt.outputs[0], mix.inputs["Factor"])
        g.links.new(low.outputs[0], mix.inputs[2])
        g.links.new(powr.outputs[0], mix.inputs[3])
        g.links.new(mix.outputs[0], comb.inputs[i])
    g.links.new(comb.outputs[0], gout.inputs[0])
    return g


# --------------------------------------------------------------------------- PCA images
def _float_image(name, width, height, float_buffer=True):
    img = bpy.data.images.get(name)
    if img is not None and (tuple(img.size) != (width, height)
                            or img.is_float != float_buffer):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, width, height, alpha=False, float_buffer=float_buffer)
    img.colorspace_settings.name = "Non-Color"
    return img


def texture_images(model, prefix, pack=True):
    """Create (or reuse) the mean and delta images of every PCA map for a hand; ``pack``
    the means into the .blend (the deltas are regenerated on load). Returns
    {map: (mean_image, delta_image)}."""
    out = {}
    for m in TEXTURE_MAPS:
        space = model.textures_space[m]
        H, W = space.size
        # 8-bit is what texture maps usually are, and a quarter of the memory Cycles would
        # load per render; the delta (signed, small) stays float.
        mean = _float_image(f"{prefix} {m} mean", W, H, float_buffer=False)
        mean.pixels.foreach_set(to_blender_pixels(np.asarray(space.mean, dtype=np.float32)))
        mean.update()
        if pack:
            mean.pack()
        (h, w), _ = rgba_basis(space)
        delta = _float_image(f"{prefix} {m} delta", w, h)
        delta.pixels.foreach_set(np.zeros(h * w * 4, dtype=np.float32))
        delta.update()
        out[m] = (mean, delta)
    return out


def update_alpha_images(model, delta_images, alpha, exact=False):
    """Rewrite the delta images for appearance coefficients alpha (10,). ``exact``: full
    resolution even for big bases (see RGBA_CACHE_MAX_TEXELS). Returns seconds."""
    t0 = time.perf_counter()
    alpha = np.zeros(N_APPEARANCE_PCA) if alpha is None else np.asarray(alpha, dtype=np.float64)
    for m in TEXTURE_MAPS:
        img = delta_images.get(m)
        if img is None:
            continue
        space = model.textures_space[m]
        n = min(len(alpha), space.basis.shape[0], N_APPEARANCE_PCA)
        coeffs = (alpha[:n] * space.std[:n]).astype(np.float32)
        (h, w), px = delta_pixels(space, coeffs, exact)
        if tuple(img.size) != (w, h):
            img.scale(w, h)
        img.pixels.foreach_set(px)
        img.update()
        img["nimble_exact"] = bool(exact or (h, w) == tuple(space.basis.shape[1:3]))
    return time.perf_counter() - t0


# --------------------------------------------------------------------------- skin
def build_skin_material(model, name, uv_map="UVMap", alpha=None, mat=None, pack=True):
    """The skin material (see the module docstring). ``mat``: an existing material to rebuild
    in place (keeps the slots that use it). Returns the material."""
    if mat is None:
        mat = bpy.data.materials.new(name)
    nt = node_tree(mat)
    nt.nodes.clear()
    mat["nimble_skin"] = True
    out = _node(nt, "ShaderNodeOutputMaterial", "Output", (1400, 0))
    bsdf = _node(nt, "ShaderNodeBsdfPrincipled", "Skin BSDF", (700, 0))
    bsdf.subsurface_method = "RANDOM_WALK_SKIN"
    bsdf.inputs["IOR"].default_value = SKIN_IOR
    bsdf.inputs["Subsurface Weight"].default_value = 1.0
    bsdf.inputs["Subsurface Radius"].default_value = skin_mean_free_path_mm()
    bsdf.inputs["Subsurface Scale"].default_value = MM_TO_BLENDER
    bsdf.inputs["Subsurface IOR"].default_value = SKIN_IOR
    bsdf.inputs["Roughness"].default_value = 0.45
    bsdf.inputs["Specular IOR Level"].default_value = 0.5
    mat["nimble_spec_gain"] = 1.0

    if model is not None and model.has_textures:
        images = texture_images(model, name, pack=pack)
        uv = _node(nt, "ShaderNodeUVMap", "UV", (-900, 0), uv_map=uv_map)
        sums = {}
        for i, m in enumerate(TEXTURE_MAPS):
            y = 400 - 400 * i
            mean_img, delta_img = images[m]
            tm = _node(nt, "ShaderNodeTexImage", f"{m} mean", (-650, y + 100), image=mean_img,
                       interpolation="Linear", extension="EXTEND")
            td = _node(nt, "ShaderNodeTexImage", f"{m} delta", (-650, y - 150), image=delta_img,
                       interpolation="Linear", extension="EXTEND")
            nt.links.new(uv.outputs["UV"], tm.inputs["Vector"])
            nt.links.new(uv.outputs["UV"], td.inputs["Vector"])
            sums[m] = _mix_add(nt, tm.outputs["Color"], td.outputs["Color"], f"{m} map",
                               (-350, y))
        dec = _node(nt, "ShaderNodeGroup", "sRGB to Linear", (-100, 400))
        dec.node_tree = srgb_to_linear_group()
        nt.links.new(sums["diffuse"].outputs[2], dec.inputs[0])
        nt.links.new(dec.outputs[0], bsdf.inputs["Base Color"])
        nmap = _node(nt, "ShaderNodeNormalMap", "Normal Map", (300, -150), space="TANGENT",
                     uv_map=uv_map)
        nt.links.new(sums["normal"].outputs[2], nmap.inputs["Color"])
        nt.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
        spec_bw = _node(nt, "ShaderNodeRGBToBW", "spec level", (-100, -400))
        nt.links.new(sums["spec"].outputs[2], spec_bw.inputs[0])
        gain = _node(nt, "ShaderNodeMath", "spec gain", (150, -400), operation="MULTIPLY")
        nt.links.new(spec_bw.outputs[0], gain.inputs[0])
        gain.inputs[1].default_value = 1.0
        nt.links.new(gain.outputs[0], bsdf.inputs["Specular IOR Level"])
        rough = _node(nt, "ShaderNodeMapRange", "spec roughness", (150, -600))
        nt.links.new(spec_bw.outputs[0], rough.inputs["Value"])
        rough.inputs["To Min"].default_value = 0.6
        rough.inputs["To Max"].default_value = 0.2
        nt.links.new(rough.outputs["Result"], bsdf.inputs["Roughness"])
        update_alpha_images(model, {m: images[m][1] for m in TEXTURE_MAPS}, alpha)
    else:
        lin = tuple(srgb_to_linear(FALLBACK_SKIN_SRGB)) + (1.0,)
        bsdf.inputs["Base Color"].default_value = lin

    # View modes: transparency = max(xray * (1 - facing^2), cutaway * [z_cut > 0]).
    lw = _node(nt, "ShaderNodeLayerWeight", "facing", (300, 500))
    lw.inputs["Blend"].default_value = 0.5
    sq = _node(nt, "ShaderNodeMath", "facing^2", (500, 500), operation="POWER")
    nt.links.new(lw.outputs["Facing"], sq.inputs[0])
    sq.inputs[1].default_value = 2.0
    inv = _node(nt, "ShaderNodeMath", "1 - facing^2", (700, 500), operation="SUBTRACT")
    inv.inputs[0].default_value = 1.0
    nt.links.new(sq.outputs[0], inv.inputs[1])
    xray = _node(nt, "ShaderNodeValue", "xray", (700, 700))
    xray.outputs[0].default_value = 0.0
    xr = _node(nt, "ShaderNodeMath", "xray amount", (900, 500), operation="MULTIPLY")
    nt.links.new(inv.outputs[0], xr.inputs[0])
    nt.links.new(xray.outputs[0], xr.inputs[1])
    tc = _node(nt, "ShaderNodeTexCoord", "cut coordinates", (300, 900))
    tc.object = bpy.data.objects.get(CUT_PLANE_NAME)
    sep = _node(nt, "ShaderNodeSeparateXYZ", "cut z", (500, 900))
    nt.links.new(tc.outputs["Object"], sep.inputs[0])
    above = _node(nt, "ShaderNodeMath", "above cut", (700, 900), operation="GREATER_THAN")
    nt.links.new(sep.outputs["Z"], above.inputs[0])
    above.inputs[1].default_value = 0.0
    cut = _node(nt, "ShaderNodeValue", "cutaway", (700, 1100))
    cut.outputs[0].default_value = 0.0
    cm = _node(nt, "ShaderNodeMath", "cut amount", (900, 900), operation="MULTIPLY")
    nt.links.new(above.outputs[0], cm.inputs[0])
    nt.links.new(cut.outputs[0], cm.inputs[1])
    fac = _node(nt, "ShaderNodeMath", "transparency", (1100, 600), operation="MAXIMUM")
    nt.links.new(xr.outputs[0], fac.inputs[0])
    nt.links.new(cm.outputs[0], fac.inputs[1])
    transp = _node(nt, "ShaderNodeBsdfTransparent", "Transparent", (900, 200))
    mix = _node(nt, "ShaderNodeMixShader", "view mix", (1200, 0))
    nt.links.new(fac.outputs[0], mix.inputs[0])
    nt.links.new(bsdf.outputs[0], mix.inputs[1])
    nt.links.new(transp.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], out.inputs["Surface"])
    mat.diffuse_color = tuple(srgb_to_linear(FALLBACK_SKIN_SRGB)) + (1.0,)
    mat.pass_index = SKIN_PASS_INDEX
    return mat


def skin_delta_images(mat):
    """{map: delta image} of a skin material built here ({} if it has no PCA textures)."""
    out = {}
    if mat is None or mat.node_tree is None:
        return out
    for m in TEXTURE_MAPS:
        node = mat.node_tree.nodes.get(f"{m} delta")
        if node is not None and node.image is not None:
            out[m] = node.image
    return out


def set_skin_alpha(mat, model, alpha, exact=False):
    """Update a skin material's maps for α (10,); ``exact``: see update_alpha_images.
    Returns the seconds it took."""
    images = skin_delta_images(mat)
    if not images or model is None or not model.has_textures:
        return 0.0
    dt = update_alpha_images(model, images, alpha, exact=exact)
    mat["nimble_alpha"] = [float(a) for a in np.asarray(alpha, dtype=float).ravel()]
    return dt


# --------------------------------------------------------------------------- bone, muscle
def _tissue_bsdf(mat, srgb, roughness, specular, ss_weight, ss_radius_mm, pass_index):
    nt = node_tree(mat)
    bsdf = nt.nodes.get("Principled BSDF")
    if bsdf is None:
        nt.nodes.clear()
        out = _node(nt, "ShaderNodeOutputMaterial", "Output", (300, 0))
        bsdf = _node(nt, "ShaderNodeBsdfPrincipled", None, (0, 0))
        nt.links.new(bsdf.outputs[0], out.inputs["Surface"])
    lin = tuple(srgb_to_linear(srgb)) + (1.0,)
    bsdf.inputs["Base Color"].default_value = lin
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Specular IOR Level"].default_value = specular
    bsdf.subsurface_method = "RANDOM_WALK"
    bsdf.inputs["Subsurface Weight"].default_value = ss_weight
    bsdf.inputs["Subsurface Radius"].default_value = ss_radius_mm
    bsdf.inputs["Subsurface Scale"].default_value = MM_TO_BLENDER
    mat.diffuse_color = lin
    mat.pass_index = pass_index
    return mat


def style_bone_material(mat, part_index):
    """Ivory cortical bone, slightly translucent; pass_index = part + 1 (bone-part masks)."""
    return _tissue_bsdf(mat, (0.86, 0.80, 0.68), 0.5, 0.4, 0.15, (1.0, 0.7, 0.5),
                        pidx.bone_material_index(part_index))


def style_muscle_material(mat, group_index):
    """Moist red muscle, a little hue change per group; pass_index = 100 + group + 1."""
    shade = 0.85 + 0.15 * ((group_index * 37) % 7) / 6.0
    return _tissue_bsdf(mat, (0.55 * shade, 0.12, 0.10), 0.35, 0.6, 0.4, (1.5, 0.5, 0.3),
                        pidx.muscle_material_index(group_index))


# --------------------------------------------------------------------------- a whole hand
def setup_hand_materials(meshes, model, alpha=None, name="NIMBLE Hand", pack=True):
    """Give a hand's meshes ({tissue: object}) the rendering materials: the PCA skin in every
    skin slot; per bone part and per muscle group the styled materials (the slot order is
    the part / group order, as the rig builds them; new materials are made when the meshes
    have no slots). Returns the skin material (or None)."""
    skin_mat = None
    if "skin" in meshes:
        obj = meshes["skin"]
        me = obj.data
        uv_map = me.uv_layers.active.name if me.uv_layers.active else "UVMap"
        old = me.materials[0] if len(me.materials) and me.materials[0] is not None else None
        reuse = old if old is not None and old.get("nimble_skin") else None
        skin_mat = build_skin_material(model, reuse.name if reuse else f"{name} skin",
                                       uv_map=uv_map, alpha=alpha, mat=reuse, pack=pack)
        if len(me.materials) == 0:
            me.materials.append(skin_mat)
        for i in range(len(me.materials)):
            me.materials[i] = skin_mat
    for tissue, style, names in (("bone", style_bone_material, None),
                                 ("muscle", style_muscle_material, MUSCLE_GROUP_NAMES)):
        obj = meshes.get(tissue)
        if obj is None:
            continue
        me = obj.data
        for i, slot_mat in enumerate(list(me.materials)):
            if slot_mat is None:
                slot_mat = bpy.data.materials.new(f"NIMBLE {tissue} {i}")
                me.materials[i] = slot_mat
            style(slot_mat, i)
    for tissue, obj in meshes.items():
        obj.pass_index = pidx.object_index(0, tissue)
    return skin_mat


def pack_skin_images(mat):
    """Pack a skin material's mean images (e.g. before saving a .blend)."""
    for m in TEXTURE_MAPS:
        node = mat.node_tree.nodes.get(f"{m} mean") if mat is not None else None
        if node is not None and node.image is not None and node.image.packed_file is None:
            node.image.pack()


def find_skin_material(skin_obj):
    if skin_obj is None:
        return None
    for m in skin_obj.data.materials:
        if m is not None and m.get("nimble_skin") and m.node_tree is not None \
                and m.node_tree.nodes.get("Skin BSDF") is not None:
            return m
    return None


def on_alpha_changed(armature):
    """The α property's update: rewrite the hand's skin maps for ``armature.nimble.alpha``.
    If the skin still has the rig's plain viewport material, the PCA skin is built first."""
    meshes = hand_meshes(armature)
    skin = meshes.get("skin")
    if skin is None:
        return 0.0
    model = get_model(armature.nimble.model_path)
    alpha = np.asarray(armature.nimble.alpha, dtype=np.float64)
    mat = find_skin_material(skin)
    rhair.set_hair_alpha(skin, model, alpha)
    if mat is None:
        t0 = time.perf_counter()
        setup_hand_materials(meshes, model, alpha=alpha, name=armature.name)
        return time.perf_counter() - t0
    return set_skin_alpha(mat, model, alpha)


# --------------------------------------------------------------------------- view modes
def ensure_cut_plane(scene, location=(0.0, 0.0, 0.0)):
    obj = bpy.data.objects.get(CUT_PLANE_NAME)
    if obj is None:
        obj = bpy.data.objects.new(CUT_PLANE_NAME, None)
        obj.empty_display_type = "PLAIN_AXES"
        obj.empty_display_size = 0.05
        obj.location = location
    if obj.name not in scene.collection.objects and not obj.users_collection:
        scene.collection.objects.link(obj)
    return obj


def set_view_mode(meshes, mode="skin", xray_strength=0.85, scene=None, cut_location=None):
    """'skin' (opaque), 'xray' (translucent skin showing muscles and bones) or 'cutaway'
    (the skin cut by the 'NIMBLE Cut Plane' empty: its local +z side is removed)."""
    if mode not in VIEW_MODES:
        raise ValueError(f"view mode: expected one of {VIEW_MODES}, got {mode!r}")
    mat = find_skin_material(meshes.get("skin"))
    if mat is None:
        return
    nodes = mat.node_tree.nodes
    nodes["xray"].outputs[0].default_value = xray_strength if mode == "xray" else 0.0
    nodes["cutaway"].outputs[0].default_value = 1.0 if mode == "cutaway" else 0.0
    if mode == "cutaway":
        scene = scene or bpy.context.scene
        plane = ensure_cut_plane(scene)
        if cut_location is not None:
            plane.location = cut_location
        nodes["cut coordinates"].object = plane
    mat["nimble_view"] = mode


# --------------------------------------------------------------------------- render handler
def make_maps_exact(scene):
    """Before a render: recompute at full resolution any skin maps that were updated at
    preview resolution (big bases only; see RGBA_CACHE_MAX_TEXELS)."""
    for obj in scene.objects:
        if obj.get("nimble_tissue") != "skin":
            continue
        mat = find_skin_material(obj)
        images = skin_delta_images(mat)
        if not images or all(img.get("nimble_exact", True) for img in images.values()):
            continue
        arm = obj.parent
        if arm is None or not hasattr(arm, "nimble"):
            continue
        set_skin_alpha(mat, get_model(arm.nimble.model_path),
                       np.asarray(arm.nimble.alpha, dtype=np.float64), exact=True)


@bpy.app.handlers.persistent
def _render_pre(scene, depsgraph=None):
    try:
        make_maps_exact(scene)
    except Exception as exc:  # noqa: BLE001 - never break a render
        print(f"NIMBLE: could not refresh the skin maps: {exc}")


def refresh_all_skins():
    """Rewrite every rig hand's skin delta images from its α (after opening a .blend: the
    delta images are generated, not saved, so they come back blank). Returns the count."""
    n = 0
    for obj in bpy.data.objects:
        if obj.get("nimble_tissue") != "skin" or obj.parent is None \
                or not hasattr(obj.parent, "nimble"):
            continue
        mat = find_skin_material(obj)
        if not skin_delta_images(mat):
            continue
        arm = obj.parent
        set_skin_alpha(mat, get_model(arm.nimble.model_path),
                       np.asarray(arm.nimble.alpha, dtype=np.float64))
        n += 1
    return n


@bpy.app.handlers.persistent
def _load_post(*_args):
    try:
        refresh_all_skins()
    except Exception as exc:  # noqa: BLE001 - e.g. the model file moved
        print(f"NIMBLE: could not restore the skin maps: {exc}")


@bpy.app.handlers.persistent
def _save_pre(*_args):
    """Pack the skins' mean maps into the file (add_hand leaves them unpacked: packing costs
    time and is needed only to save)."""
    try:
        for mat in bpy.data.materials:
            if mat.get("nimble_skin") and mat.node_tree is not None:
                pack_skin_images(mat)
    except Exception as exc:  # noqa: BLE001 - never block a save
        print(f"NIMBLE: could not pack the skin maps: {exc}")


def texture_rig_skin(skin_obj, model, name):
    """``rig.hand``'s skin hook: the PCA skin on a new rig hand at once, its mean maps left
    unpacked (packing costs time; ``_save_pre`` packs them when the file is saved)."""
    setup_hand_materials({"skin": skin_obj}, model, name=name, pack=False)


_HANDLERS = (("render_pre", _render_pre), ("load_post", _load_post), ("save_pre", _save_pre))


def register_handlers():
    for kind, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, kind)
        if fn not in handlers:
            handlers.append(fn)
    if texture_rig_skin not in hand.SKIN_MATERIAL_HOOKS:
        hand.SKIN_MATERIAL_HOOKS.append(texture_rig_skin)


def unregister_handlers():
    for kind, fn in _HANDLERS:
        handlers = getattr(bpy.app.handlers, kind)
        for h in list(handlers):
            if getattr(h, "__name__", "") == fn.__name__ and \
                    getattr(h, "__module__", "") == __name__:
                handlers.remove(h)
    hand.SKIN_MATERIAL_HOOKS[:] = [h for h in hand.SKIN_MATERIAL_HOOKS
                                   if getattr(h, "__name__", "") != texture_rig_skin.__name__]
