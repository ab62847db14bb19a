"""Where Kajiya's native core comes from.

In the development tree `./tools/setup.sh` builds the core next to this file
(`addon/_core.abi3.so`). In the installed extension the core ships as the
abi3 wheel `kajiya_core` (tools/build_extension.sh), which Blender unpacks
into its extension site-packages; the add-on itself carries no binary.
Import it from here: `from .native import _core`.
"""

from importlib import import_module

try:
    _core = import_module(f"{__package__}._core")  # the development tree: `from . import _core`
except ImportError as _dev_error:
    try:
        from kajiya_core import _core  # the installed extension's wheel
    except ImportError as _wheel_error:
        raise ImportError(
            "Kajiya's native core is not built: run ./tools/setup.sh "
            f"(tried {__package__}._core: {_dev_error}; kajiya_core._core: {_wheel_error})"
        ) from _wheel_error

__all__ = ["_core"]
