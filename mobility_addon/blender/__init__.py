"""Blender glue: the only part of the add-on that imports bpy."""
