"""The Geometry Nodes modifiers around the wrinkles' cloth on the skin: ``STORE_MODIFIER``
records the plain skinned positions just before the cloth, ``LIMIT_MODIFIER`` after it caps
each vertex's cloth offset (a safety net: the skin never leaves the plain surface by more than
that) and drops the attribute again, and ``FINAL_COLLISION_MODIFIER`` keeps the cloth outside
the muscles. See docs/WRINKLES.md."""

import bpy

from ..rig import collision as rig_collision
from ..rig.nodes import geometry_group
from ..rig.util import hand_meshes

#: the Cloth modifier itself (set up by ``rendering.wrinkles``)
MODIFIER = "NIMBLE Wrinkles"
STORE_MODIFIER = "NIMBLE Wrinkles Plain"
LIMIT_MODIFIER = "NIMBLE Wrinkles Limit"
#: the skin-muscle collision again, after the cloth: the cloth's own collision response can
#: leave a vertex a little inside a muscle where the skin is pressed hardest
FINAL_COLLISION_MODIFIER = "NIMBLE Wrinkles Collision"
#: the cloth may move a skin vertex at most this far (m) from its plain skinned position
MAX_OFFSET = 0.0035
STORE_GROUP = "NIMBLE Wrinkles Store Plain"
LIMIT_GROUP = "NIMBLE Wrinkles Limit Offset"
PLAIN_ATTRIBUTE = "nimble_plain_co"


def _store_group():
    ng = bpy.data.node_groups.get(STORE_GROUP)
    if ng is not None:
        return ng
    ng, gin, gout = geometry_group(STORE_GROUP)
    store = ng.nodes.new("GeometryNodeStoreNamedAttribute")
    store.data_type, store.domain = "FLOAT_VECTOR", "POINT"
    store.inputs["Name"].default_value = PLAIN_ATTRIBUTE
    pos = ng.nodes.new("GeometryNodeInputPosition")
    ng.links.new(gin.outputs[0], store.inputs["Geometry"])
    ng.links.new(pos.outputs["Position"], store.inputs["Value"])
    ng.links.new(store.outputs["Geometry"], gout.inputs[0])
    return ng


def _limit_group():
    """offset = P - plain; P' = plain + offset * min(1, max / |offset|); drop the attribute."""
    ng = bpy.data.node_groups.get(LIMIT_GROUP)
    if ng is not None:
        return ng
    ng, gin, gout = geometry_group(LIMIT_GROUP)
    sock = ng.interface.new_socket(name="Max Offset", in_out="INPUT", socket_type="NodeSocketFloat")
    sock.default_value, sock.min_value = MAX_OFFSET, 0.0
    nodes, links = ng.nodes, ng.links
    plain = nodes.new("GeometryNodeInputNamedAttribute")
    plain.data_type = "FLOAT_VECTOR"
    plain.inputs["Name"].default_value = PLAIN_ATTRIBUTE
    pos = nodes.new("GeometryNodeInputPosition")
    sub = nodes.new("ShaderNodeVectorMath")
    sub.operation = "SUBTRACT"
    links.new(pos.outputs["Position"], sub.inputs[0])
    links.new(plain.outputs["Attribute"], sub.inputs[1])
    length = nodes.new("ShaderNodeVectorMath")
    length.operation = "LENGTH"
    links.new(sub.outputs["Vector"], length.inputs[0])
    safe = nodes.new("ShaderNodeMath")
    safe.operation = "MAXIMUM"
    links.new(length.outputs["Value"], safe.inputs[0])
    safe.inputs[1].default_value = 1e-12
    ratio = nodes.new("ShaderNodeMath")
    ratio.operation = "DIVIDE"
    links.new(gin.outputs["Max Offset"], ratio.inputs[0])
    links.new(safe.outputs["Value"], ratio.inputs[1])
    factor = nodes.new("ShaderNodeMath")
    factor.operation = "MINIMUM"
    links.new(ratio.outputs["Value"], factor.inputs[0])
    factor.inputs[1].default_value = 1.0
    scale = nodes.new("ShaderNodeVectorMath")
    scale.operation = "SCALE"
    links.new(sub.outputs["Vector"], scale.inputs[0])
    links.new(factor.outputs["Value"], scale.inputs["Scale"])
    add = nodes.new("ShaderNodeVectorMath")
    add.operation = "ADD"
    links.new(plain.outputs["Attribute"], add.inputs[0])
    links.new(scale.outputs["Vector"], add.inputs[1])
    setp = nodes.new("GeometryNodeSetPosition")
    links.new(gin.outputs["Geometry"], setp.inputs["Geometry"])
    links.new(plain.outputs["Exists"], setp.inputs["Selection"])
    links.new(add.outputs["Vector"], setp.inputs["Position"])
    remove = nodes.new("GeometryNodeRemoveAttribute")
    remove.inputs["Name"].default_value = PLAIN_ATTRIBUTE
    links.new(setp.outputs["Geometry"], remove.inputs["Geometry"])
    links.new(remove.outputs["Geometry"], gout.inputs[0])
    return ng


def set_limit_modifiers(skin, max_offset):
    """Put STORE_MODIFIER right before the cloth and LIMIT_MODIFIER right after it (or remove
    both when max_offset is None)."""
    if max_offset is None:
        remove_limit_modifiers(skin)
        return
    store = skin.modifiers.get(STORE_MODIFIER) or skin.modifiers.new(STORE_MODIFIER, "NODES")
    store.node_group = _store_group()
    limit = skin.modifiers.get(LIMIT_MODIFIER) or skin.modifiers.new(LIMIT_MODIFIER, "NODES")
    limit.node_group = _limit_group()
    key = limit.node_group.interface.items_tree["Max Offset"].identifier
    limit[key] = float(max_offset)
    names = [m.name for m in skin.modifiers]
    cloth_at = names.index(MODIFIER)
    store_at = names.index(STORE_MODIFIER)
    skin.modifiers.move(store_at, cloth_at - (store_at < cloth_at))
    names = [m.name for m in skin.modifiers]
    skin.modifiers.move(names.index(LIMIT_MODIFIER), len(names) - 1)


def set_final_collision(arm, skin):
    """The last modifier of a wrinkled skin: the rig's skin-muscle collision (2 mm), so the
    cloth result never ends inside a muscle. Only with a muscle mesh."""

    muscle = hand_meshes(arm).get("muscle")
    mod = skin.modifiers.get(FINAL_COLLISION_MODIFIER)
    if muscle is None:
        if mod is not None:
            skin.modifiers.remove(mod)
        return
    if mod is None:
        mod = rig_collision.add_modifier(skin, muscle, FINAL_COLLISION_MODIFIER)
    names = [m.name for m in skin.modifiers]
    skin.modifiers.move(names.index(FINAL_COLLISION_MODIFIER), len(names) - 1)


def remove_limit_modifiers(skin):
    for name in (STORE_MODIFIER, LIMIT_MODIFIER):
        mod = skin.modifiers.get(name)
        if mod is not None:
            skin.modifiers.remove(mod)
    for name in (STORE_GROUP, LIMIT_GROUP):
        ng = bpy.data.node_groups.get(name)
        if ng is not None and ng.users == 0:
            bpy.data.node_groups.remove(ng)
