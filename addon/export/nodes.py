"""Node-tree access that works from Blender 4.2 to 5.x."""

import bpy


def node_tree(idblock):
    """The shader node tree Cycles would use, or None for the legacy colour.

    Blender 5.0 always uses nodes and deprecates `use_nodes`; before it, a
    material or world with use_nodes off renders its plain colour."""
    if bpy.app.version < (5, 0, 0) and not idblock.use_nodes:
        return None
    return idblock.node_tree


def upstream(socket):
    """The node feeding an input socket, following muted nodes' pass-through."""
    while socket.is_linked:
        link = socket.links[0]
        if not link.is_valid or getattr(link, "is_muted", False):
            return None
        node = link.from_node
        if node.bl_idname == "NodeReroute":
            socket = node.inputs[0]
        elif node.mute:
            # A muted node passes its first internal link through, as Blender does.
            if not node.internal_links:
                return None
            socket = node.internal_links[0].from_socket
        else:
            return node
    return None
