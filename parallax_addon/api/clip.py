"""Clip edges: mix the surface with a Transparent BSDF where the displaced UV leaves [0, 1]."""

from . import record
from .errors import ParallaxError
from .reading import output_node

NODES = ("Parallax Clip Transparent", "Parallax Clip")


def surface_output(tree):
    """The active Material Output, which must have a shader on its Surface."""
    out = output_node(tree)
    if not out.inputs["Surface"].is_linked:
        raise ParallaxError("clip_edges needs a Material Output with a linked Surface; connect a shader first")
    return out


def add(tree, output, node, links):
    """Insert the clip between the surface shader and `output`, driven by `node`'s Mask; the replaced
    Surface link is appended to `links`. Returns the added node names."""
    surface = output.inputs["Surface"]
    shader = surface.links[0].from_socket
    transparent = tree.nodes.new("ShaderNodeBsdfTransparent")
    mix = tree.nodes.new("ShaderNodeMixShader")
    transparent.name = transparent.label = NODES[0]
    mix.name = mix.label = NODES[1]
    mix.location = (output.location.x - 200, output.location.y)
    transparent.location = (output.location.x - 400, output.location.y - 150)
    links.append(record.link_record(surface, shader))
    tree.links.new(node.outputs["Mask"], mix.inputs["Fac"])
    tree.links.new(transparent.outputs[0], mix.inputs[1])
    tree.links.new(shader, mix.inputs[2])
    tree.links.new(mix.outputs[0], surface)
    return [transparent.name, mix.name]


def remove(tree, state):
    """Take the clip nodes out again and give the Material Output its shader back."""
    link = state.pop("clip_link")
    record.restore_link(tree, link)
    state["links"].remove(link)
    record.remove_nodes(tree, state["clip"])
    state["nodes"] = [n for n in state["nodes"] if n not in state["clip"]]
    state["clip"] = []
