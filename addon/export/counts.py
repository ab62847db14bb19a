"""How often the export read each thing from Blender: ("mesh", object) for
a mesh read (to_mesh), ("instance", object) for an instance moved to world
space, ("material", material), ("lights",), ("world",). The incremental
exports (viewport edits, animation frames with Persistent Data) are judged
by it: an edit of one object must read that object only."""

from collections import Counter

COUNTS = Counter()
