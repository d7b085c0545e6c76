"""Pure numpy core of Mobility Controllers. Never imports bpy."""
