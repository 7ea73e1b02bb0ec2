"""Reading what a material already has: its active Material Output, and the settings of a Displacement
node that feeds it (for apply(from_displacement=True))."""

from . import layout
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
    for name in ("Midlevel", "Scale"):
        if disp.inputs[name].is_linked:
            raise ParallaxError(
                "from_displacement: the Displacement node's {} is linked, not a value; {}".format(name, hint)
            )
    if disp.space not in ("OBJECT", "WORLD"):
        raise ParallaxError(
            "from_displacement: Displacement space {!r} is not supported (Object or World); {}".format(disp.space, hint)
        )
    height = disp.inputs["Height"]
    link = height.links[0] if height.is_linked else None
    # Color into Height is Blender's colour-to-float (luminance): channel L is exactly that.
    src, channel = (link.from_node, "A" if link.from_socket.identifier == "Alpha" else "L") if link else (None, "L")
    if src is not None and src.bl_idname in ("ShaderNodeSeparateColor", "ShaderNodeSeparateRGB"):
        channel = {"Red": "R", "Green": "G", "Blue": "B", "R": "R", "G": "G", "B": "B"}.get(link.from_socket.name, "R")
        if getattr(src, "mode", "RGB") != "RGB":
            raise ParallaxError(
                "from_displacement: the Separate Color node is in {} mode; use RGB, {}".format(src.mode, hint)
            )
        inner = src.inputs[0].links[0] if src.inputs[0].is_linked else None
        src = inner.from_node if inner is not None else None
    if src is None or src.bl_idname != "ShaderNodeTexImage" or src.image is None:
        raise ParallaxError(
            "from_displacement: the Displacement node's Height does not come from an Image Texture; {}".format(hint)
        )
    coords = layout.coordinates(src)
    if coords.problem:
        raise ParallaxError("from_displacement: {}; {}".format(coords.problem, hint))
    settings = dict(
        height=src,
        channel=channel,
        units=disp.space,
        scale=disp.inputs["Scale"].default_value,
        midlevel=disp.inputs["Midlevel"].default_value,
    )
    return settings, sock.links[0]
