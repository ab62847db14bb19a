"""Kajiya: a Monte Carlo global-illumination render engine for Blender.

The add-on registers the KAJIYA RenderEngine, its settings (scene.kajiya) and
its Render Properties panels. The tracing core is the native module `_core`,
built from core/ by ./tools/setup.sh.
"""

from . import engine, properties, ui

_modules = (properties, engine, ui)


def register():
    for m in _modules:
        m.register()


def unregister():
    for m in reversed(_modules):
        m.unregister()
