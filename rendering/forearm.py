"""The forearm's looks in Blender, and the mesh builder's forearm: its own object grown from
the hand's wrist loop (``nimble_addon.forearm``), the hand's stump hidden by a Mask modifier,
and a material that continues the hand's skin. (A rig hand's forearm is built by
``rig/forearm.py``; ``texture_rig_forearm``, registered in its material hooks, gives it the
same material, and ``RigForearm`` lets the render scene treat both alike.)

- Object "<hand> forearm", ``obj["nimble_tissue"] = "forearm"``, object pass index
  ``FOREARM_OBJECT_INDEX``, material pass index ``FOREARM_PASS_INDEX`` (so the skin's
  material-index mask, 200, leaves it out).
- The skin object gets a vertex group ``STUMP_GROUP`` (the skin past the cut) and an inverted
  Mask modifier on it: the hand's skin ends at the forearm's first ring, which is that loop of
  skin vertices, so the seam is watertight.
- Material: a copy of the hand's skin material (same images, so α updates reach it) whose base
  colour, normal and specular fade from the hand's textures at the seam
  (``nimble_forearm_fade`` = 1) to the forearm's own skin: the wrist's low-frequency colour for
  the current α (``nimble_forearm_colour``, per vertex, constant along the arm) with a smooth
  mottle, pores as a fine bump, and a dry forearm's specular.
"""

import bpy
import numpy as np

from ..nimble_addon import forearm as core
from ..nimble_addon.colour import srgb_to_linear
from ..nimble_addon.pass_index import FOREARM_MATERIAL, TISSUE_INDEX
from ..rig import forearm as rig_forearm
from ..rig.models import get_model
from ..rig.side import axes as side_axes
from .material import find_skin_material

FOREARM_OBJECT_INDEX = TISSUE_INDEX["forearm"]
FOREARM_PASS_INDEX = FOREARM_MATERIAL
STUMP_GROUP = "NIMBLE stump"
FADE_ATTR = rig_forearm.FADE_ATTR
COLOUR_ATTR = rig_forearm.COLOUR_ATTR
#: Specular level and roughness of the forearm's own skin (a dry, slightly sheeny dorsum).
FOREARM_SPEC = 0.28
FOREARM_ROUGHNESS = 0.5


def _node(nt, kind, name, location, **props):
    n = nt.nodes.new(kind)
    n.name = n.label = name
    n.location = location
    for k, v in props.items():
        setattr(n, k, v)
    return n


def damp_seam_subsurface(mat):
    """Multiply a skin material's subsurface weight by 1 - the mesh attribute
    ``SUBSURFACE_ATTR`` (0 where a mesh lacks it): near the forearm's seam, where Cycles'
    random walk would lose the light that leaves one object through the open seam and draw a
    dark line, the skin scatters less. Idempotent."""
    nt = mat.node_tree
    if nt is None or nt.nodes.get("seam subsurface") is not None:
        return
    bsdf = nt.nodes.get("Skin BSDF")
    if bsdf is None:
        return
    sock = bsdf.inputs["Subsurface Weight"]
    link = next((lk for lk in nt.links if lk.to_socket == sock), None)
    attr = _node(nt, "ShaderNodeAttribute", "seam subsurface", (100, -900),
                 attribute_name=rig_forearm.SUBSURFACE_ATTR)
    keep = _node(nt, "ShaderNodeMath", "1 - seam subsurface", (300, -900), operation="SUBTRACT")
    keep.inputs[0].default_value = 1.0
    nt.links.new(attr.outputs["Fac"], keep.inputs[1])
    mul = _node(nt, "ShaderNodeMath", "seam subsurface weight", (500, -900),
                operation="MULTIPLY")
    if link is not None:
        nt.links.new(link.from_socket, mul.inputs[0])
    else:
        mul.inputs[0].default_value = sock.default_value
    nt.links.new(keep.outputs[0], mul.inputs[1])
    nt.links.new(mul.outputs[0], sock)


def forearm_material(skin_mat, name):
    """A copy of the skin material ``skin_mat`` that fades into the forearm's skin (see the
    module docstring)."""
    mat = skin_mat.copy()
    mat.name = name
    mat["nimble_skin"] = False
    mat["nimble_forearm"] = True
    mat.pass_index = FOREARM_PASS_INDEX
    nt = mat.node_tree
    nodes = nt.nodes
    bsdf = nodes["Skin BSDF"]
    fade = _node(nt, "ShaderNodeAttribute", "forearm fade", (-100, 900), attribute_name=FADE_ATTR)
    col = _node(nt, "ShaderNodeAttribute", "forearm colour", (-100, 700),
                attribute_name=COLOUR_ATTR)
    coords = _node(nt, "ShaderNodeTexCoord", "forearm coordinates", (-700, 800))
    # mottle: ~1 cm blotches of +-6 % albedo; pores: a fine bump (0.4 mm cells)
    mottle = _node(nt, "ShaderNodeTexNoise", "forearm mottle", (-500, 900))
    mottle.inputs["Scale"].default_value = 90.0
    mottle.inputs["Detail"].default_value = 3.0
    nt.links.new(coords.outputs["Object"], mottle.inputs["Vector"])
    mr = _node(nt, "ShaderNodeMapRange", "mottle amount", (-300, 900))
    mr.inputs["To Min"].default_value = 0.94
    mr.inputs["To Max"].default_value = 1.06
    nt.links.new(mottle.outputs["Fac"], mr.inputs["Value"])
    tint = _node(nt, "ShaderNodeMix", "forearm albedo", (100, 750), data_type="RGBA",
                 blend_type="MULTIPLY")
    tint.inputs["Factor"].default_value = 1.0
    nt.links.new(col.outputs["Color"], tint.inputs["A"])
    nt.links.new(mr.outputs["Result"], tint.inputs["B"])
    base_link = next((lk for lk in nt.links if lk.to_socket == bsdf.inputs["Base Color"]), None)
    blend = _node(nt, "ShaderNodeMix", "forearm blend", (350, 650), data_type="RGBA")
    nt.links.new(fade.outputs["Fac"], blend.inputs["Factor"])
    nt.links.new(tint.outputs["Result"], blend.inputs["A"])
    if base_link is not None:
        nt.links.new(base_link.from_socket, blend.inputs["B"])
    else:  # a model without textures: the skin's flat colour
        blend.inputs["B"].default_value = bsdf.inputs["Base Color"].default_value
    nt.links.new(blend.outputs["Result"], bsdf.inputs["Base Color"])
    # normal: the hand's normal map fades out, pores come in
    nmap = nodes.get("Normal Map")
    pores = _node(nt, "ShaderNodeTexVoronoi", "forearm pores", (-500, 1100))
    pores.inputs["Scale"].default_value = 2500.0
    nt.links.new(coords.outputs["Object"], pores.inputs["Vector"])
    bump = _node(nt, "ShaderNodeBump", "forearm bump", (500, -250))
    bump.inputs["Strength"].default_value = 0.12
    bump.inputs["Distance"].default_value = 0.0002
    nt.links.new(pores.outputs["Distance"], bump.inputs["Height"])
    inv_fade = _node(nt, "ShaderNodeMath", "1 - fade", (100, 1000), operation="SUBTRACT")
    inv_fade.inputs[0].default_value = 1.0
    nt.links.new(fade.outputs["Fac"], inv_fade.inputs[1])
    bstr = _node(nt, "ShaderNodeMath", "bump strength", (300, 1000), operation="MULTIPLY")
    bstr.inputs[1].default_value = 0.12
    nt.links.new(inv_fade.outputs[0], bstr.inputs[0])
    nt.links.new(bstr.outputs[0], bump.inputs["Strength"])
    if nmap is not None:
        nt.links.new(fade.outputs["Fac"], nmap.inputs["Strength"])
        nt.links.new(nmap.outputs["Normal"], bump.inputs["Normal"])
    nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    # specular level and roughness fade to the forearm's
    for sock_name, value, label in (("Specular IOR Level", FOREARM_SPEC, "forearm spec"),
                                    ("Roughness", FOREARM_ROUGHNESS, "forearm roughness")):
        sock = bsdf.inputs[sock_name]
        link = next((lk for lk in nt.links if lk.to_socket == sock), None)
        mix = _node(nt, "ShaderNodeMix", label, (500, -500 if sock_name == "Roughness" else -400),
                    data_type="FLOAT")
        nt.links.new(fade.outputs["Fac"], mix.inputs["Factor"])
        mix.inputs["A"].default_value = value
        if link is not None:
            nt.links.new(link.from_socket, mix.inputs["B"])
        else:
            mix.inputs["B"].default_value = sock.default_value
        nt.links.new(mix.outputs["Result"], sock)
    return mat


class ForearmObject:
    """The forearm of one mesh-builder hand: ``update(out, beta)`` after every forward pass,
    ``set_alpha(alpha)`` when the appearance changes."""

    def __init__(self, scene, model, skin_obj, skin_mat, length_mm, name, to_world,
                 side="right"):
        self.model = model
        self.layout = core.build_layout(model, length_mm)
        self._to_world = to_world
        self.side = side
        lay = self.layout
        me = bpy.data.meshes.new(f"{name} forearm")
        me.vertices.add(lay.n_vertices)
        faces = core.side_faces(lay, side).astype(np.int32)
        me.loops.add(faces.size)
        me.loops.foreach_set("vertex_index", faces.ravel())
        me.polygons.add(len(faces))
        me.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
        me.update(calc_edges=True)
        uv = me.uv_layers.new(name=skin_obj.data.uv_layers.active.name
                              if skin_obj.data.uv_layers.active else "UVMap")
        self._uv = core.corner_uvs(model, lay).astype(np.float32)  # right-hand winding
        uv.data.foreach_set("uv", self._corner_uv(side).ravel())
        fade = me.attributes.new(FADE_ATTR, "FLOAT", "POINT")
        fade.data.foreach_set("value", lay.fade.astype(np.float32))
        me.attributes.new(COLOUR_ATTR, "FLOAT_COLOR", "POINT")
        me.polygons.foreach_set("use_smooth", np.ones(len(faces), dtype=bool))
        if skin_mat is not None:
            damp_seam_subsurface(skin_mat)
        self.material = forearm_material(skin_mat, f"{name} forearm skin") if skin_mat else None
        if self.material is not None:
            me.materials.append(self.material)
        obj = bpy.data.objects.new(f"{name} forearm", me)
        obj["nimble_tissue"] = "forearm"
        obj.pass_index = FOREARM_OBJECT_INDEX
        scene.collection.objects.link(obj)
        self.obj = obj
        # hide the hand's stump: an inverted Mask on the skin past the cut
        group = skin_obj.vertex_groups.get(STUMP_GROUP) or skin_obj.vertex_groups.new(
            name=STUMP_GROUP)
        group.add(np.nonzero(lay.hidden)[0].tolist(), 1.0, "REPLACE")
        mask = skin_obj.modifiers.new("NIMBLE stump", "MASK")
        mask.vertex_group = STUMP_GROUP
        mask.invert_vertex_group = True
        self.skin_obj, self.mask = skin_obj, mask
        rig_forearm.add_seam_normals(obj, skin_obj, len(lay.loop))
        rig_forearm.set_seam_subsurface(skin_obj.data, me, lay)

    def _corner_uv(self, side):
        return self._uv[:, [0, 2, 1]] if side == "left" else self._uv

    def set_side(self, side):
        """Re-wind the faces (and their UVs) for a right or left hand."""
        if side == self.side:
            return
        self.side = side
        me = self.obj.data
        me.loops.foreach_set("vertex_index",
                             core.side_faces(self.layout, side).astype(np.int32).ravel())
        me.uv_layers[0].data.foreach_set("uv", self._corner_uv(side).ravel())
        me.update()

    def set_location(self, offset):
        self.obj.location = tuple(offset)

    def update(self, out, beta):
        """Move the forearm to a forward output ``out`` of shape ``beta`` (normalized, (20,))."""
        v = core.forearm_from_forward(self.model, self.layout, out, beta)[0]
        co = self._to_world(v).astype(np.float32)
        self.obj.data.vertices.foreach_set("co", co.ravel())
        self.obj.data.update()

    def set_alpha(self, alpha):
        """The forearm's own colour for appearance α (10,): the wrist's low-frequency colour."""
        set_forearm_colour(self.obj.data, self.model, self.layout, alpha)

    def set_visible(self, visible):
        self.obj.hide_render = self.obj.hide_viewport = not visible
        self.mask.show_render = self.mask.show_viewport = bool(visible)

    def remove(self):
        me = self.obj.data
        bpy.data.objects.remove(self.obj)
        if me.users == 0:
            bpy.data.meshes.remove(me)
        if self.material is not None and self.material.users == 0:
            bpy.data.materials.remove(self.material)


def set_forearm_colour(me, model, layout, alpha):
    """Write the forearm's own colour for appearance α (10,) (the wrist's low-frequency colour,
    linear RGB) into mesh ``me``'s ``COLOUR_ATTR``; nothing for a model without textures."""
    if not model.has_textures or model.skin_uv is None:
        return
    c = core.loop_colour(model.textures_space["diffuse"], layout, model, alpha)
    lin = srgb_to_linear(c)[layout.loop_pos]
    rgba = np.concatenate([lin, np.ones((len(lin), 1))], 1).astype(np.float32)
    me.attributes[COLOUR_ATTR].data.foreach_set("color", rgba.ravel())
    me.update()


# --------------------------------------------------------------------------- rig hands
def _rig_layout(arm, obj, model):
    return core.cached_layout(model, float(obj.get("nimble_forearm_mm",
                                                       arm.nimble.forearm_mm)))[0]


def texture_rig_forearm(obj, skin_obj, model, arm):
    """``rig.forearm``'s material hook: the skin-continuing material (a copy of the hand's PCA
    skin, sharing its images) and the wrist colour for the hand's α."""
    skin_mat = find_skin_material(skin_obj)
    if skin_mat is None:
        return
    damp_seam_subsurface(skin_mat)
    obj.data.materials.clear()
    obj.data.materials.append(forearm_material(skin_mat, f"{arm.name} forearm skin"))
    set_forearm_colour(obj.data, model, _rig_layout(arm, obj, model),
                       np.asarray(arm.nimble.alpha, dtype=np.float64))


def refresh_rig_forearm(arm):
    """After a rig hand's skin material was rebuilt: its subsurface fades at the seam again
    and the forearm's wrist colour follows the hand's α."""
    skin_mat = find_skin_material(rig_forearm.skin_of(arm))
    if skin_mat is not None and rig_forearm.forearm_of(arm) is not None:
        damp_seam_subsurface(skin_mat)
    update_rig_forearm_colour(arm)


def update_rig_forearm_colour(arm):
    """After an α change of a rig hand: its forearm's wrist colour follows."""
    obj = rig_forearm.forearm_of(arm)
    if obj is None:
        return
    model = get_model(arm.nimble.model_path)
    set_forearm_colour(obj.data, model, _rig_layout(arm, obj, model),
                       np.asarray(arm.nimble.alpha, dtype=np.float64))


class RigForearm:
    """A rig hand's forearm seen by the render scene (the interface of ``ForearmObject``): the
    rig's drivers and bones move it, so only colour, visibility and removal are done here."""

    def __init__(self, arm, model):
        self.arm, self.model = arm, model
        self.obj = rig_forearm.forearm_of(arm)
        self.layout = _rig_layout(arm, self.obj, model)
        skin = rig_forearm.skin_of(arm)
        self.skin = skin

        skin_mat = find_skin_material(skin)
        if skin_mat is not None:  # (a rebuilt skin material loses the damping)
            damp_seam_subsurface(skin_mat)

    def set_alpha(self, alpha):
        set_forearm_colour(self.obj.data, self.model, self.layout, alpha)

    def set_visible(self, visible):
        """Show or hide the forearm; the skin's stump faces go out or back in with it (views
        without the forearm show the closed hand)."""
        self.obj.hide_render = self.obj.hide_viewport = not visible
        if self.skin is None:
            return
        if visible:
            rig_forearm.hide_stump(self.skin.data, self.layout)
        else:
            rig_forearm.show_stump(self.skin.data, self.model, side_axes(self.arm))

    def update(self, out, beta):
        """Nothing to do: the rig's shape keys and bones pose the forearm."""

    def set_location(self, offset):
        """Nothing to do: the forearm is a child of the armature."""

    def remove(self):
        rig_forearm.remove_forearm(self.arm)


def register_hooks():
    if texture_rig_forearm not in rig_forearm.FOREARM_MATERIAL_HOOKS:
        rig_forearm.FOREARM_MATERIAL_HOOKS.append(texture_rig_forearm)


def unregister_hooks():
    rig_forearm.FOREARM_MATERIAL_HOOKS[:] = [
        h for h in rig_forearm.FOREARM_MATERIAL_HOOKS
        if getattr(h, "__name__", "") != texture_rig_forearm.__name__]
