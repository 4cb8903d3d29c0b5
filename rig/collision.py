"""Skin collision: a Geometry Nodes modifier that keeps the (surface) skin at least ``Offset``
outside the muscles, after skinning.

For every skin surface vertex p, q is the nearest point on the muscle surface and n the
muscle normal there; p is inside when (p - q)·n < 0. Vertices inside, or outside but closer
than the offset, move to q + offset · (outward direction); this is repeated PASSES times, so
a vertex pushed close to another part of the muscles is pushed again. Blender's Shrinkwrap 'Outside'
mode was tried first: with the nearest-surface method it misjudged the side for vertices far
from the target (and moved them onto it); with the target-normal method it pushed along the
smooth normal and left vertices closer than the offset. See docs/RIG.md."""

import bpy

from ..nimble_addon.constants import MUSCLE_GROUP_NAMES
from .nodes import float_math, vector_math

N_MUSCLE_GROUPS = len(MUSCLE_GROUP_NAMES)

GROUP_NAME = "NIMBLE Skin Collision"
MODIFIER_NAME = "NIMBLE Collision"
PASSES = 6
SURFACE_ATTRIBUTE = "nimble_surface"


def _outer_surface(nodes, links, muscle):
    """The muscles' outer surface: the union (Manifold solver) of the groups, separated by the
    ``nimble_group_face`` attribute. Posed groups can overlap; on the plain union of their
    surfaces a skin vertex inside one group but nearest to another group's face would be
    judged outside. Falls back to the plain surfaces if the union is empty (non-manifold
    input, e.g. some authors' meshes)."""
    union = nodes.new("GeometryNodeMeshBoolean")
    union.operation = "UNION"
    union.solver = "MANIFOLD"
    group = nodes.new("GeometryNodeInputNamedAttribute")
    group.data_type = "INT"
    group.inputs["Name"].default_value = "nimble_group_face"
    for g in range(N_MUSCLE_GROUPS):
        cmp = nodes.new("FunctionNodeCompare")
        cmp.data_type = "INT"
        cmp.operation = "EQUAL"
        links.new(group.outputs["Attribute"], cmp.inputs[2])
        cmp.inputs[3].default_value = g
        sep = nodes.new("GeometryNodeSeparateGeometry")
        sep.domain = "FACE"
        links.new(muscle, sep.inputs["Geometry"])
        links.new(cmp.outputs["Result"], sep.inputs["Selection"])
        links.new(sep.outputs["Selection"], union.inputs["Mesh 2"])
    size = nodes.new("GeometryNodeAttributeDomainSize")
    size.component = "MESH"
    links.new(union.outputs["Mesh"], size.inputs["Geometry"])
    empty = nodes.new("FunctionNodeCompare")
    empty.data_type = "INT"
    empty.operation = "EQUAL"
    links.new(size.outputs["Face Count"], empty.inputs[2])
    empty.inputs[3].default_value = 0
    switch = nodes.new("GeometryNodeSwitch")
    switch.input_type = "GEOMETRY"
    links.new(empty.outputs["Result"], switch.inputs["Switch"])
    links.new(union.outputs["Mesh"], switch.inputs["False"])
    links.new(muscle, switch.inputs["True"])
    return switch.outputs["Output"]


def node_group():
    """The shared collision node group (created on first use)."""
    ng = bpy.data.node_groups.get(GROUP_NAME)
    if ng is not None and ng.bl_idname == "GeometryNodeTree":
        return ng
    ng = bpy.data.node_groups.new(GROUP_NAME, "GeometryNodeTree")
    iface = ng.interface
    iface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    iface.new_socket("Target", in_out="INPUT", socket_type="NodeSocketObject")
    off = iface.new_socket("Offset", in_out="INPUT", socket_type="NodeSocketFloat")
    off.default_value = 0.002
    off.min_value = 0.0
    iface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = ng.nodes, ng.links
    gi = nodes.new("NodeGroupInput")
    go = nodes.new("NodeGroupOutput")
    info = nodes.new("GeometryNodeObjectInfo")
    info.transform_space = "RELATIVE"
    links.new(gi.outputs["Target"], info.inputs["Object"])
    position = nodes.new("GeometryNodeInputPosition")
    normal = nodes.new("GeometryNodeInputNormal")
    target_mesh = _outer_surface(nodes, links, info.outputs["Geometry"])

    def sample(value):
        node = nodes.new("GeometryNodeSampleNearestSurface")
        node.data_type = "FLOAT_VECTOR"
        links.new(target_mesh, node.inputs[0])
        links.new(value, node.inputs[1])
        return node.outputs[0]

    q = sample(position.outputs["Position"])
    n = sample(normal.outputs["Normal"])
    d = vector_math(nodes, "SUBTRACT", position.outputs["Position"], q, links=links).outputs[0]
    side = vector_math(nodes, "DOT_PRODUCT", d, n, links=links).outputs["Value"]
    dist = vector_math(nodes, "LENGTH", d, links=links).outputs["Value"]
    # sign = +1 outside, -1 inside
    outside = float_math(nodes, "GREATER_THAN", side, -1e-12, links).outputs[0]
    twice = float_math(nodes, "MULTIPLY", outside, 2.0, links).outputs[0]
    sign = float_math(nodes, "ADD", twice, -1.0, links).outputs[0]
    signed = float_math(nodes, "MULTIPLY", dist, sign, links).outputs[0]
    push = float_math(nodes, "LESS_THAN", signed, gi.outputs["Offset"], links).outputs[0]
    outward = vector_math(nodes, "SCALE", d, None, links=links)
    links.new(sign, outward.inputs["Scale"])
    outward = vector_math(nodes, "NORMALIZE", outward.outputs[0], links=links).outputs[0]
    # on the surface (d = 0) use the normal
    tiny = float_math(nodes, "LESS_THAN", dist, 1e-9, links).outputs[0]
    mix = nodes.new("GeometryNodeSwitch")
    mix.input_type = "VECTOR"
    cmp = nodes.new("FunctionNodeCompare")
    cmp.data_type = "FLOAT"
    cmp.operation = "GREATER_THAN"
    links.new(tiny, cmp.inputs[0])
    cmp.inputs[1].default_value = 0.5
    links.new(cmp.outputs[0], mix.inputs[0])
    links.new(outward, mix.inputs[1])
    links.new(n, mix.inputs[2])
    scaled = vector_math(nodes, "SCALE", mix.outputs[0], None, links=links)
    links.new(gi.outputs["Offset"], scaled.inputs["Scale"])
    target = vector_math(nodes, "ADD", q, scaled.outputs[0], links=links).outputs[0]

    surface = nodes.new("GeometryNodeInputNamedAttribute")
    surface.data_type = "BOOLEAN"
    surface.inputs["Name"].default_value = SURFACE_ATTRIBUTE
    pushb = nodes.new("FunctionNodeCompare")
    pushb.data_type = "FLOAT"
    pushb.operation = "GREATER_THAN"
    links.new(push, pushb.inputs[0])
    pushb.inputs[1].default_value = 0.5
    both = nodes.new("FunctionNodeBooleanMath")
    both.operation = "AND"
    links.new(pushb.outputs[0], both.inputs[0])
    links.new(surface.outputs["Attribute"], both.inputs[1])
    # The same fields feed PASSES Set Position nodes in a row; each evaluates them on its
    # own input, so a vertex pushed near another part of the muscles is pushed again.
    geometry = gi.outputs["Geometry"]
    for _ in range(PASSES):
        setpos = nodes.new("GeometryNodeSetPosition")
        links.new(geometry, setpos.inputs["Geometry"])
        links.new(both.outputs[0], setpos.inputs["Selection"])
        links.new(target, setpos.inputs["Position"])
        geometry = setpos.outputs["Geometry"]
    links.new(geometry, go.inputs[0])
    return ng


def add_modifier(skin, muscle, name, offset=0.002):
    mod = skin.modifiers.new(name, "NODES")
    mod.node_group = node_group()
    items = {i.name: i.identifier for i in mod.node_group.interface.items_tree
             if getattr(i, "in_out", None) == "INPUT"}
    mod[items["Target"]] = muscle
    mod[items["Offset"]] = float(offset)
    return mod
