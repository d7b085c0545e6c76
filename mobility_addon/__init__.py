"""Mobility Controllers: turn one captured step cycle into a controller with known coverage.

The Blender layer is imported in ``register()`` only, so ``mobility_addon.core`` imports in any
Python that has numpy, without bpy.
"""

import logging

# Quiet by default: a user or a batch run turns it on (logging.basicConfig, the CLI's --verbose).
logging.getLogger(__name__).addHandler(logging.NullHandler())

_modules = ()


def register():
    global _modules
    from .blender import compiled, operators, panels, properties

    _modules = (properties, operators, panels, compiled)
    for module in _modules:
        module.register()


def unregister():
    global _modules
    for module in reversed(_modules):
        module.unregister()
    _modules = ()
