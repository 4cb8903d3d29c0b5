"""Node-tree helpers shared by the Blender side's materials and Geometry Nodes groups."""

import bpy


def node_tree(idblock):
    """The node tree of a material or world, switched on where Blender has the switch (4.x;
    5.0 data-blocks always use their tree and deprecate ``use_nodes``)."""
    if bpy.app.version < (5, 0, 0):
        idblock.use_nodes = True
    return idblock.node_tree


def new_node(nt, kind, name=None, location=(0, 0), **props):
    """A node of type ``kind`` in tree ``nt``, named and labelled ``name``, with ``props`` set."""
    n = nt.nodes.new(kind)
    if name:
        n.name = n.label = name
    n.location = location
    for k, v in props.items():
        setattr(n, k, v)
    return n


def vector_math(nodes, op, *inputs, links):
    """A Vector Math node doing ``op`` on the given sockets (None: left unlinked)."""
    node = nodes.new("ShaderNodeVectorMath")
    node.operation = op
    for i, src in enumerate(inputs):
        if src is not None:
            links.new(src, node.inputs[i])
    return node


def float_math(nodes, op, a, b, links):
    """A Math node doing ``op`` on ``a``, ``b``: sockets are linked, numbers set."""
    node = nodes.new("ShaderNodeMath")
    node.operation = op
    for i, src in enumerate((a, b)):
        if isinstance(src, (int, float)):
            node.inputs[i].default_value = src
        else:
            links.new(src, node.inputs[i])
    return node


def geometry_group(name):
    """A new Geometry Nodes group with a geometry input and output: (group, input, output)."""
    ng = bpy.data.node_groups.new(name, "GeometryNodeTree")
    ng.interface.new_socket(name="Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    ng.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gin, gout = ng.nodes.new("NodeGroupInput"), ng.nodes.new("NodeGroupOutput")
    gin.location, gout.location = (-600, 0), (600, 0)
    return ng, gin, gout
