"""Build the README's user scene: what a Cycles user's file holds beyond the
thesis, in one room, and save it as a .blend file.

Usage:
    python scenes/showcase.py OUT.blend
    blender -b --python scenes/showcase.py -- OUT.blend

Under a Sky Texture and its sun: a floor whose checker goes through a
Mapping node, with a Noise bump; a brushed (anisotropic) metal ball, a rough
glass ball, a cloud (a Principled Volume whose density is a Noise Texture
through a Color Ramp) and a panel whose emission is a Wave Texture. The
add-on's default "As Cycles" models, 8 bounces, 2 volume bounces.
"""

import math
import os
import sys

import bpy  # must come before bmesh when running as the bpy module

SCENES_DIR = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, SCENES_DIR)
import cornell_box as cb  # noqa: E402
import user_scenes as us  # noqa: E402


def _floor(nt, p):
    us.checker_color(nt, p, 5.0, 20.0, (0.7, 0.62, 0.5), (0.12, 0.1, 0.09))
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 30.0
    bump = nt.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 0.3
    nt.links.new(noise.outputs["Fac"], bump.inputs["Height"])
    nt.links.new(bump.outputs["Normal"], p.inputs["Normal"])


def _cloud(scene):
    mat, nt, out = cb._new_material("Cloud")
    vol = nt.nodes.new("ShaderNodeVolumePrincipled")
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 2.5
    noise.inputs["Detail"].default_value = 4.0
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position = 0.45
    ramp.color_ramp.elements[1].position = 0.7
    math_node = nt.nodes.new("ShaderNodeMath")
    math_node.operation = 'MULTIPLY'
    math_node.inputs[1].default_value = 15.0
    nt.links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], math_node.inputs[0])
    nt.links.new(math_node.outputs["Value"], vol.inputs["Density"])
    nt.links.new(vol.outputs["Volume"], out.inputs["Volume"])
    bpy.ops.mesh.primitive_cube_add(size=1.4, location=(1.8, 1.2, 1.0))
    obj = bpy.context.object
    obj.name = "Cloud"
    obj.data.materials.append(mat)


def _panel(scene):
    mat, nt, out = cb._new_material("WavePanel")
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (1.0, 0.55, 0.25, 1.0)
    wave = nt.nodes.new("ShaderNodeTexWave")
    wave.inputs["Scale"].default_value = 3.0
    ramp = nt.nodes.new("ShaderNodeMapRange")
    ramp.inputs["To Max"].default_value = 6.0
    nt.links.new(wave.outputs["Fac"], ramp.inputs["Value"])
    nt.links.new(ramp.outputs["Result"], em.inputs["Strength"])
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    cb.quad_object("Panel", [(-2.6, 2.2, 0.2), (-1.0, 2.6, 0.2), (-1.0, 2.6, 1.6), (-2.6, 2.2, 1.6)],
                   (0.24, -0.97, 0.0), mat)


def _sky(scene):
    world, nt = cb.new_world()
    sky = nt.nodes.new("ShaderNodeTexSky")
    if hasattr(sky, "sky_type"):
        for kind in ("MULTIPLE_SCATTERING", "SINGLE_SCATTERING", "NISHITA"):
            try:
                sky.sky_type = kind
                break
            except TypeError:
                continue
    sky.sun_elevation = math.radians(20.0)
    sky.sun_rotation = math.radians(-40.0)
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = 0.08
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(sky.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world


def _register_kajiya():
    """Kajiya's settings need its properties: a value waiting in the scene's
    ID properties reaches an IntProperty's group only for some (Volume Max
    Bounces does not), so the add-on of this checkout is registered."""
    if hasattr(bpy.types.Scene, "kajiya"):
        return
    sys.path.insert(0, os.path.dirname(SCENES_DIR))
    try:
        import addon
        addon.register()
    except ImportError:
        pass


def build(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _register_kajiya()
    scene = bpy.context.scene
    scene.name = "showcase"
    floor_mat, nt, p = us.principled("Floor", (0.5, 0.5, 0.5), 0.35)
    _floor(nt, p)
    obj = us.floor("Floor", 6.0, 0.0, floor_mat)
    obj.data.uv_layers.new(name="UVMap")
    brushed, _, bp = us.principled("Brushed", (0.9, 0.85, 0.8), 0.3, metallic=1.0)
    bp.inputs["Anisotropic"].default_value = 0.8
    cb.uv_sphere_object("Brushed", (-1.2, 0.6, 0.8), 0.8, brushed)
    glass, _, gp = us.principled("RoughGlass", (0.95, 0.98, 1.0), 0.15)
    gp.inputs["Transmission Weight"].default_value = 1.0
    cb.uv_sphere_object("Glass", (0.3, -1.0, 0.6), 0.6, glass)
    _cloud(scene)
    _panel(scene)
    _sky(scene)
    us.camera(scene, (0.0, -6.0, 2.6), (75.0, 0.0, 0.0), lens=32.0)
    cb.setup_render(scene, bounces=8, resolution=us.RESOLUTION)
    if hasattr(scene, "kajiya"):
        scene.kajiya.glossy_model = 'CYCLES'
        if hasattr(scene.kajiya, "volume_max_bounces"):
            scene.kajiya.volume_max_bounces = 2
    else:
        scene["kajiya"] = {"glossy_model": 2, "volume_max_bounces": 2}
    scene.cycles.volume_bounces = 2
    return cb.save(path)


def main(argv=None):
    argv = list(sys.argv if argv is None else argv)
    args = argv[argv.index("--") + 1:] if "--" in argv else argv[1:]
    if len(args) != 1:
        sys.stderr.write("usage: showcase.py OUT.blend\n")
        return 2
    print(f"saved {build(*args)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
