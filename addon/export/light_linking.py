"""Light and shadow linking (Object > Shading > Light Linking), as Blender's
depsgraph turns it into the sets Cycles reads
(source/blender/depsgraph/intern/depsgraph_light_linking.cc):

- every emitter's receiver (blocker) collection gets a bit c; every object
  in it, directly or through a child collection, is included in or excluded
  from c by the link state of its first level in that collection;
- objects with the same include and exclude masks form a light set, numbered
  from 1 (0: every object in no collection), at most 64 sets;
- an emitter of collection c lights (is blocked by) the objects of the sets
  that include c, or, when none does, of every set that does not exclude it:
  its membership mask over the sets.

The core gets, per world triangle, its object's receiver and blocker sets
and the emitter entry of an emissive object, and per light its emitter
entry; entry 0 is every set. Nothing when no emitter names a collection.
"""

from dataclasses import dataclass, field

import numpy as np

ALL = (1 << 64) - 1
MAX_SETS = 64
MAX_EMITTERS = 255  # entries, with 0 for the unlinked


@dataclass
class Links:
    receiver: dict = field(default_factory=dict)   # object name -> receiver light set
    blocker: dict = field(default_factory=dict)    # object name -> blocker (shadow) set
    emitter: dict = field(default_factory=dict)    # emitter object name -> entry in masks
    masks: list = field(default_factory=lambda: [(ALL, ALL)])  # (light, shadow) membership

    def of(self, name):
        """(receiver set, blocker set, emitter entry) of an object."""
        return (self.receiver.get(name, 0), self.blocker.get(name, 0), self.emitter.get(name, 0))

    def masks_array(self):
        return np.array(self.masks, np.uint64).reshape(-1, 2)


def _walk(collection, state, out, seen):
    """Every object under collection (its children first, as Blender walks
    them), each with the link state given."""
    if collection.name_full in seen:
        return
    seen = seen | {collection.name_full}
    for child in collection.children:
        _walk(child, state, out, seen)
    for ob in collection.objects:
        out.append((ob.original.name_full, state))


def _members(collection):
    """(object name, 'INCLUDE' | 'EXCLUDE') for every object reachable from
    collection, the state that of its first level (collection_objects and
    collection_children run parallel to objects and children)."""
    out = []
    for child, link in zip(collection.children, collection.collection_children):
        _walk(child, link.light_linking.link_state, out, {collection.name_full})
    for ob, link in zip(collection.objects, collection.collection_objects):
        out.append((ob.original.name_full, link.light_linking.link_state))
    return out


def _sets(emitter_collections, warnings, what):
    """Blender's LinkingData for one kind (receivers or blockers):
    object -> set number, and for each collection bit its membership mask."""
    masks = {}  # object name -> [include, exclude]
    for bit, coll in enumerate(emitter_collections):
        for name, state in _members(coll):
            inc, exc = masks.setdefault(name, [0, 0])
            if state == 'EXCLUDE':
                masks[name] = [inc & ~(1 << bit), exc | (1 << bit)]
            else:
                masks[name] = [inc | (1 << bit), exc & ~(1 << bit)]
    ids, of_object = {}, {}
    for name, (inc, exc) in masks.items():
        key = (inc, exc)
        if key not in ids:
            if len(ids) + 1 >= MAX_SETS:
                warnings.append(f"Light linking: more than {MAX_SETS - 1} distinct {what} sets; "
                                f"object '{name}' is linked as an unlinked one")
                continue
            ids[key] = len(ids) + 1
        of_object[name] = ids[key]
    membership = []
    for bit in range(len(emitter_collections)):
        inc = sum(1 << s for (i, _), s in ids.items() if i >> bit & 1)
        exc = sum(1 << s for (_, e), s in ids.items() if e >> bit & 1)
        membership.append((inc if inc else ALL) & ~exc & ALL)
    return of_object, membership


def scene_links(emitters, warnings):
    """Links of the scene, or None if it has none. emitters: (object name,
    receiver collection | None, blocker collection | None) of every light
    and emissive object."""
    emitters = [e for e in emitters if e[1] is not None or e[2] is not None]
    if not emitters:
        return None
    links = Links()
    recv_colls, block_colls = [], []
    for _, r, b in emitters:
        for coll, lst in ((r, recv_colls), (b, block_colls)):
            if coll is not None and all(c.name_full != coll.name_full for c in lst):
                lst.append(coll)
    if len(recv_colls) > MAX_SETS or len(block_colls) > MAX_SETS:
        warnings.append(f"Light linking: more than {MAX_SETS} collections; the rest are ignored")
        recv_colls, block_colls = recv_colls[:MAX_SETS], block_colls[:MAX_SETS]
    links.receiver, recv_member = _sets(recv_colls, warnings, "receiver")
    links.blocker, block_member = _sets(block_colls, warnings, "blocker")
    entry = {(ALL, ALL): 0}
    for name, r, b in emitters:
        ri = next((i for i, c in enumerate(recv_colls) if r is not None and c.name_full == r.name_full), None)
        bi = next((i for i, c in enumerate(block_colls) if b is not None and c.name_full == b.name_full), None)
        key = (recv_member[ri] if ri is not None else ALL, block_member[bi] if bi is not None else ALL)
        if key not in entry:
            if len(entry) >= MAX_EMITTERS:
                warnings.append(f"Light linking: more than {MAX_EMITTERS - 1} distinct emitters; "
                                f"'{name}' lights every object")
                continue
            entry[key] = len(entry)
            links.masks.append(key)
        links.emitter[name] = entry[key]
    return links


def object_collections(obj):
    """(receiver, blocker) collections of an object's light linking."""
    ll = getattr(obj, "light_linking", None)
    if ll is None:
        return None, None
    return ll.receiver_collection, ll.blocker_collection
