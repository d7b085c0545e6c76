"""Mobility Controllers: turn one captured step cycle into a controller with known coverage."""

from .blender import operators, panels, properties

_modules = (properties, operators, panels)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
