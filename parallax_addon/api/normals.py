"""The Normal output's wiring: with shading_normal on, every shader whose Normal input is free reads
the group's Normal (a Normal input that is already linked, e.g. to a normal map, is left alone)."""

from . import record


def free_normal_inputs(tree, node):
    """The unlinked Normal inputs of the shader nodes (nodes with a shader output) in `tree`."""
    found = []
    for other in tree.nodes:
        if other == node or not any(s.type == "SHADER" for s in other.outputs):
            continue
        socket = next((s for s in other.inputs if s.identifier == "Normal"), None)
        if socket is not None and not socket.is_linked and socket.enabled:
            found.append(socket)
    return found


def wire(tree, node, links):
    """Link `node`'s Normal output into every free shader Normal input; each is appended to `links`
    (as a free input, so remove() unlinks it again). Returns the records."""
    added = []
    for socket in free_normal_inputs(tree, node):
        added.append(record.link_record(socket, None))
        tree.links.new(node.outputs["Normal"], socket)
    links += added
    return added


def unwire(tree, state):
    """Free the Normal inputs wire() linked."""
    for link in state.pop("normal", []):
        record.restore_link(tree, link)
        if link in state["links"]:
            state["links"].remove(link)
