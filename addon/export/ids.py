"""Object and material identities for the Object Index, Material Index,
Cryptomatte and UV passes, exported only when the view layer asks for one
of them (the UV pass reads whether an object's mesh has a UV map).

An object is a depsgraph instance, named as Cycles names it (blender/
object.cpp, sync_object): the instanced object's name, its pass_index, and
for Cryptomatte Asset the name of its topmost parent (its own without one).
A material is a registry row, named by its Blender material ("default_surface",
Cycles' default shader, for faces without one). Cryptomatte ids are
MurmurHash3_x86_32 of the name (seed 0) as a float with the exponent kept off
0 and 255 (Cycles' util_hash_to_float, Blender's BKE_cryptomatte_hash_to_float),
so every id is a finite non-zero float and 0 marks an empty slot.
"""

import json
import struct

import numpy as np

from . import aovs

# Cycles' layer names, in its order (engine.py: list_render_passes), and the view-layer toggles.
CRYPTO_LAYERS = (("use_pass_cryptomatte_object", "CryptoObject"),
                 ("use_pass_cryptomatte_material", "CryptoMaterial"),
                 ("use_pass_cryptomatte_asset", "CryptoAsset"))
# The name Cycles gives the surface of faces without a material.
DEFAULT_SURFACE = "default_surface"


def murmur3_32(data, seed=0):
    """MurmurHash3_x86_32 (Appleby), as Cycles' util_murmur_hash3."""
    c1, c2, mask = 0xcc9e2d51, 0x1b873593, 0xffffffff
    h, n = seed & mask, len(data)
    tail = n - n % 4
    for (k,) in struct.iter_unpack("<I", data[:tail]):
        k = (k * c1) & mask
        k = ((k << 15) | (k >> 17)) & mask
        h ^= (k * c2) & mask
        h = ((h << 13) | (h >> 19)) & mask
        h = (h * 5 + 0xe6546b64) & mask
    k = int.from_bytes(data[tail:], "little")
    if n % 4:
        k = (k * c1) & mask
        k = ((k << 15) | (k >> 17)) & mask
        h ^= (k * c2) & mask
    h ^= n
    h ^= h >> 16
    h = (h * 0x85ebca6b) & mask
    h ^= h >> 13
    h = (h * 0xc2b2ae35) & mask
    return h ^ (h >> 16)


def hash_to_float(h):
    """The hash's bits as a float32, its exponent clamped to [1, 254]."""
    exponent = min(max((h >> 23) & 0xff, 1), 254)
    bits = (h & 0x807fffff) | (exponent << 23)
    return struct.unpack("<f", struct.pack("<I", bits))[0]


def cryptomatte_id(name):
    return hash_to_float(murmur3_32(name.encode("utf-8")))


def crypto_depth(view_layer):
    """(Cryptomatte passes a layer, (id, coverage) slots): Cycles' Levels
    rounded up to pairs, at most 16 (its list_render_passes and sync_film)."""
    passes = (min(16, view_layer.pass_cryptomatte_depth) + 1) // 2
    return passes, 2 * passes


def crypto_layers(view_layer):
    """The Cryptomatte layers the view layer asks for: CryptoObject, ..."""
    return [name for toggle, name in CRYPTO_LAYERS if getattr(view_layer, toggle, False)]


def wanted(view_layer):
    """Whether the view layer asks for a pass that reads identities."""
    if view_layer is None:
        return False
    return bool(getattr(view_layer, "use_pass_object_index", False)
                or getattr(view_layer, "use_pass_material_index", False) or crypto_layers(view_layer)
                or getattr(view_layer, "use_pass_uv", False) or aovs.layer_aovs(view_layer))


def asset_name(obj):
    """Cycles' Cryptomatte asset: the topmost parent's name, the object's own without one."""
    parent = obj.parent
    if parent is None:
        return obj.name
    while parent.parent is not None:
        parent = parent.parent
    return parent.name


class Identities:
    """The objects and materials of one export: rows of object_ids and
    material_ids, and the names the Cryptomatte manifests list."""

    def __init__(self):
        self.rows = {}           # (pass index, name, asset, has a UV map) -> row
        self.materials = {}      # registry row -> (pass index, name)
        self.blender_materials = {}  # registry row -> its Blender material

    def object_row(self, obj, has_uv_map):
        key = (int(obj.pass_index), obj.name, asset_name(obj), bool(has_uv_map))
        return self.rows.setdefault(key, len(self.rows))

    def note_materials(self, materials, slot_map):
        """The Blender material behind each registry row of an object's slots."""
        for mat, row in zip(materials, slot_map.tolist()):
            if row not in self.materials:
                self.materials[row] = (0, DEFAULT_SURFACE) if mat is None else (int(mat.pass_index), mat.name)
                if mat is not None:
                    self.blender_materials[row] = mat

    def arrays(self, material_count, flat_pieces, instance_pieces, layer_aovs=(), warnings=None, programs=()):
        """Scene keywords: tri_object, instance_object, object_ids,
        material_ids, and material_aovs and aov_programs for the AOVs [(name,
        channels)] given (programs: the registry's MaterialProgram per row)."""
        objects = np.zeros((max(len(self.rows), 1), 4), np.float32)
        for (index, name, asset, has_uv), row in self.rows.items():
            objects[row] = (index, cryptomatte_id(name), cryptomatte_id(asset), float(has_uv))
        mats = np.zeros((material_count, 2), np.float32)
        for row in range(material_count):
            index, name = self.materials.get(row, (0, DEFAULT_SURFACE))
            mats[row] = (index, cryptomatte_id(name))
        counts = [len(p.local.tris) for p in flat_pieces]
        tri_object = np.repeat(np.array([p.object_id for p in flat_pieces], np.int32), counts).astype(np.int32)
        instance_object = np.array([p.object_id for p in instance_pieces], np.int32) if instance_pieces else None
        table, aov_programs = aovs.material_table(self.blender_materials, material_count, layer_aovs,
                                                  warnings if warnings is not None else [],
                                                  programs) if layer_aovs else (None, None)
        return {"tri_object": tri_object, "instance_object": instance_object, "object_ids": objects,
                "material_ids": mats, "material_aovs": table, "aov_programs": aov_programs}

    def manifests(self, used_materials):
        """Each Cryptomatte layer's names (CryptoObject, CryptoMaterial, CryptoAsset) -> sorted list."""
        return {"CryptoObject": sorted({name for _, name, _, _ in self.rows}),
                "CryptoMaterial": sorted({self.materials.get(r, (0, DEFAULT_SURFACE))[1] for r in used_materials}),
                "CryptoAsset": sorted({asset for _, _, asset, _ in self.rows})}


def manifest_fields(view_layer_name, layer, names):
    """The render result's metadata for one Cryptomatte layer, as Cycles
    writes it (blender/session.cpp, add_cryptomatte_layer) and Blender's
    Cryptomatte node reads it: cryptomatte/<7 hex digits of the layer
    name's hash>/name, hash, conversion, manifest (name -> 8 hex digits)."""
    full = f"{view_layer_name}.{layer}"
    prefix = f"cryptomatte/{murmur3_32(full.encode('utf-8')):08x}"[:len("cryptomatte/") + 7] + "/"
    manifest = json.dumps({n: f"{murmur3_32(n.encode('utf-8')):08x}" for n in names}, separators=(",", ":"),
                          ensure_ascii=False)
    return [(prefix + "name", full), (prefix + "hash", "MurmurHash3_32"),
            (prefix + "conversion", "uint32_to_float32"), (prefix + "manifest", manifest)]
