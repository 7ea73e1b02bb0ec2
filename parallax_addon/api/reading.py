"""Reading what a material already has: its active Material Output, and the settings of a Displacement
node that feeds it (for apply(from_displacement=True))."""

from . import height_chain, layout
from .errors import ParallaxError


def output_node(tree):
    """The active Material Output (the first one if none is marked active)."""
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    active = [n for n in outputs if n.is_active_output] or outputs
    if not active:
        raise ParallaxError("the material has no Material Output node; add one (Shift A > Output)")
    return active[0]


def has_displacement_node(tree):
    """Whether a Displacement node feeds the tree's active output (what from_displacement reads)."""
    try:
        sock = output_node(tree).inputs["Displacement"]
    except ParallaxError:
        return False
    return sock.is_linked and sock.links[0].from_node.bl_idname == "ShaderNodeDisplacement"


def from_displacement(tree):
    """apply() settings from the Displacement node on the active Material Output, and its link."""
    out = output_node(tree)
    sock = out.inputs["Displacement"]
    hint = "or pass height=, scale=, midlevel= and units= yourself"
    if not sock.is_linked or sock.links[0].from_node.bl_idname != "ShaderNodeDisplacement":
        raise ParallaxError(
            "from_displacement: the Material Output's Displacement is not fed by a Displacement node; {}".format(hint)
        )
    disp = sock.links[0].from_node
    # Scale and Midlevel: the node's values, or a Value node's (height_chain.constant_input)
    values = {name: height_chain.constant_input(disp, name, hint) for name in ("Midlevel", "Scale")}
    if disp.space not in ("OBJECT", "WORLD"):
        raise ParallaxError(
            "from_displacement: Displacement space {!r} is not supported (Object or World); {}".format(disp.space, hint)
        )
    # The height source: an Image Texture, directly or through an RGB Separate Color (an image
    # height), or through scalar and colour nodes (a Chain: a generated height group; api/height_chain.py)
    src, channel, chain = height_chain.read_height(disp, hint)
    coords = layout.coordinates(src)
    if coords.problem:
        raise ParallaxError("from_displacement: {}; {}".format(coords.problem, hint))
    settings = dict(
        height=src if chain is None else chain,
        channel=channel,
        units=disp.space,
        scale=values["Scale"],
        midlevel=values["Midlevel"],
    )
    return settings, sock.links[0]


def chain_bypassed(tree, image):
    """The names of the scalar nodes (ColorRamp, Math...) through which the output's Displacement node
    reads `image`, or []: then height=`image` alone would drop them (apply refuses it). Reads only."""
    if image is None or not has_displacement_node(tree):
        return []
    try:
        taken, _link = from_displacement(tree)
    except ParallaxError:  # a height the add-on cannot take: not a chain on this image
        return []
    chain = taken["height"]
    return chain.names if isinstance(chain, height_chain.Chain) and chain.image_node.image == image else []
