"""Coverage-quality maps in the scene: grid meshes on the floor at the clip's start frame, cell
colours in a colour attribute, numbers as named face attributes (see the Spreadsheet), one
material for Solid (Attribute) and Material Preview, a legend, all in "Mobility Maps"."""

from __future__ import annotations

import bpy
import numpy as np

from ..core.grid import MapGrid

COLLECTION = "Mobility Maps"
COLOUR = "quality"  # the colour attribute the material and Solid mode show
MAP_TAG = "mobility_map"  # custom property on map objects: "<clip>|<kind>"
MATERIAL = "Mobility Map"
LAYER_SPACING = 0.25  # m between the layers of a volume
LIFT = 0.002  # m above the floor, so the map does not z-fight with a ground plane


def map_collection(scene):
    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION)
    if coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def remove_maps(tag: str) -> int:
    """Delete the map objects (and their meshes, legend included) made with `tag`."""
    doomed = [o for o in bpy.data.objects if o.get(MAP_TAG) == tag]
    for obj in doomed:
        data = obj.data
        bpy.data.objects.remove(obj)
        if data is not None and data.users == 0:
            (bpy.data.meshes if isinstance(data, bpy.types.Mesh) else bpy.data.curves).remove(data)
    return len(doomed)


def map_material():
    """Cells coloured by the colour attribute; uncovered cells (alpha 0) see-through."""
    mat = bpy.data.materials.get(MATERIAL)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(MATERIAL)
    if bpy.app.version < (5, 0, 0):  # node materials are the only kind from 5.0 on
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = COLOUR
    emit = nodes.new("ShaderNodeEmission")
    clear = nodes.new("ShaderNodeBsdfTransparent")
    mix = nodes.new("ShaderNodeMixShader")
    out = nodes.new("ShaderNodeOutputMaterial")
    links.new(attr.outputs["Color"], emit.inputs["Color"])
    links.new(attr.outputs["Alpha"], mix.inputs["Fac"])
    links.new(clear.outputs[0], mix.inputs[1])
    links.new(emit.outputs[0], mix.inputs[2])
    links.new(mix.outputs[0], out.inputs["Surface"])
    for node, x in ((attr, -600), (emit, -300), (clear, -300), (mix, -100), (out, 100)):
        node.location.x = x
    clear.location.y = 150
    mat.diffuse_color = (1.0, 1.0, 1.0, 1.0)
    return mat


def _grid_mesh(name: str, grid, layers: int):
    """Quads of every cell of `layers` stacked grids; faces ordered layer, row, column."""
    xs = grid.x0 + np.arange(grid.cols + 1) * grid.cell
    ys = grid.y0 + np.arange(grid.rows + 1) * grid.cell
    per = (grid.rows + 1) * (grid.cols + 1)
    verts = np.zeros((layers, grid.rows + 1, grid.cols + 1, 3))
    verts[..., 0] = xs[None, None, :]
    verts[..., 1] = ys[None, :, None]
    verts[..., 2] = LIFT + LAYER_SPACING * np.arange(layers)[:, None, None]
    r, c = np.meshgrid(np.arange(grid.rows), np.arange(grid.cols), indexing="ij")
    first = r * (grid.cols + 1) + c
    quad = np.stack([first, first + 1, first + grid.cols + 2, first + grid.cols + 1], axis=-1)
    faces = (quad[None] + per * np.arange(layers)[:, None, None, None]).reshape(-1, 4)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.reshape(-1, 3).tolist(), [], faces.tolist())
    mesh.update()
    return mesh


def _set_face_colours(mesh, colours: np.ndarray) -> None:
    """Per-face RGBA (F, 4), sRGB, into the CORNER colour attribute Solid mode can show."""
    attr = mesh.color_attributes.new(COLOUR, "FLOAT_COLOR", "CORNER")
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    attr.data.foreach_set(
        "color_srgb", np.repeat(colours, sizes, axis=0).astype(np.float32).ravel()
    )
    mesh.color_attributes.active_color = attr
    mesh.color_attributes.render_color_index = mesh.color_attributes.find(COLOUR)


def _set_face_attributes(mesh, values: dict) -> None:
    for name, arr in values.items():
        arr = np.asarray(arr).ravel()
        if arr.dtype == bool:
            kind, data = "BOOLEAN", arr
        elif np.issubdtype(arr.dtype, np.integer):
            kind, data = "INT", arr.astype(np.int32)
        else:
            kind, data = "FLOAT", arr.astype(np.float32)
        mesh.attributes.new(name, kind, "FACE").data.foreach_set("value", data)


def _legend(name: str, entries, cell: float, x: float, y_top: float, coll, parent, tag):
    """Colour swatches with their labels, right of the map; one mesh and one text each."""
    size = max(cell * 2, 0.05)
    swatches = []
    for k in range(len(entries)):
        y = y_top - (k + 1) * size * 1.5
        swatches.append([(x, y), (x + size, y), (x + size, y + size), (x, y + size)])
    verts = [(px, py, LIFT) for quad in swatches for px, py in quad]
    faces = [(4 * k, 4 * k + 1, 4 * k + 2, 4 * k + 3) for k in range(len(entries))]
    mesh = bpy.data.meshes.new(name + " Legend")
    mesh.from_pydata(verts, [], faces)
    _set_face_colours(mesh, np.array([rgba for _, rgba in entries]))
    mesh.materials.append(map_material())
    objects = [bpy.data.objects.new(name + " Legend", mesh)]
    ink = bpy.data.materials.get(MATERIAL + " Label")  # dark labels in Solid mode and renders
    if ink is None:
        ink = bpy.data.materials.new(MATERIAL + " Label")
        ink.diffuse_color = (0.02, 0.02, 0.02, 1.0)
        principled = ink.node_tree and ink.node_tree.nodes.get("Principled BSDF")
        if principled is not None:
            principled.inputs["Base Color"].default_value = ink.diffuse_color
    for k, (label, _) in enumerate(entries):
        curve = bpy.data.curves.new("%s Legend %d" % (name, k), "FONT")
        curve.body, curve.size = label, size * 0.7
        curve.materials.append(ink)
        text = bpy.data.objects.new("%s Legend %d" % (name, k), curve)
        text.color = ink.diffuse_color  # Blender 4.5 shows a text's object colour instead
        text.location = (x + size * 1.4, y_top - (k + 1) * size * 1.5 + size * 0.15, LIFT)
        objects.append(text)
    for obj in objects:
        obj.parent = parent
        obj[MAP_TAG] = tag
        coll.objects.link(obj)
    return objects


def _start_marker(name: str, cell: float, coll, parent, tag):
    """A black arrow at the start frame's origin, pointing along the initial facing (+Y)."""
    s = max(cell * 2.5, 0.06)
    mesh = bpy.data.meshes.new(name + " Start")
    mesh.from_pydata(
        [(-0.5 * s, -0.6 * s, 2 * LIFT), (0.5 * s, -0.6 * s, 2 * LIFT), (0.0, 0.9 * s, 2 * LIFT)],
        [],
        [(0, 1, 2)],
    )
    _set_face_colours(mesh, np.array([[0.0, 0.0, 0.0, 1.0]]))
    mesh.materials.append(map_material())
    obj = bpy.data.objects.new(name + " Start", mesh)
    obj.parent, obj[MAP_TAG] = parent, tag
    coll.objects.link(obj)
    return obj


def build_map_objects(scene, cmap, name: str, tag: str, start_matrix) -> bpy.types.Object:
    """The scene objects of a map (replacing those of the same tag); returns the grid object.

    Face attributes: ``covered``, ``class``, ``ik_frames``, ``continuity_frames`` (and the
    frames of each motion check it counts: ``speed_frames``, ``knee_frames``, ``heel_frames``,
    ``yaw_frames``, ``crouch_frames``, ``heading_frames``, ``balance_frames``),
    ``collision_frames`` and the reaching parameters ``stretch`` (m), ``turn`` and
    ``orientation`` (rad); orientation maps add ``valid_share`` and each cell's lowest and
    highest fully valid orientation, ``valid_min`` and ``valid_max`` (rad);
    volumes stack their layers.
    """
    remove_maps(tag)
    coll = map_collection(scene)
    grid = cmap.grid
    mesh = _grid_mesh(name, grid, len(cmap.layers))
    _set_face_colours(mesh, cmap.cell_colours().reshape(-1, 4))
    _set_face_attributes(mesh, cmap.cell_attributes())
    mesh.materials.append(map_material())
    obj = bpy.data.objects.new(name, mesh)
    obj.matrix_world = start_matrix
    obj[MAP_TAG] = tag
    coll.objects.link(obj)

    x_max, y_max = grid.extent[1], grid.extent[3]
    _legend(name, cmap.legend(), grid.cell, x_max + 2 * grid.cell, y_max, coll, obj, tag)
    _start_marker(name, grid.cell, coll, obj, tag)
    return obj


def planar_cells(clip_name: str):
    """(grid, classes (rows, cols), the map object's world matrix) of a clip's planar map in
    the scene, read from the map object itself, or None without one."""
    tag = "%s|PLANAR" % clip_name
    obj = next(
        (
            o
            for o in bpy.data.objects
            if o.get(MAP_TAG) == tag and o.type == "MESH" and "class" in o.data.attributes
        ),
        None,
    )
    if obj is None:
        return None
    mesh = obj.data
    co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    xs, ys = np.unique(co[0::3]), np.unique(co[1::3])
    classes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.attributes["class"].data.foreach_get("value", classes)
    rows, cols = len(ys) - 1, len(xs) - 1
    if rows < 1 or cols < 1 or rows * cols != len(classes):
        return None  # not a planar grid (a volume's layers, or edited by hand)
    cell = float(xs[-1] - xs[0]) / cols
    grid = MapGrid(float(xs[0]), float(ys[0]), cell, rows, cols)
    return grid, classes.reshape(rows, cols), np.array(obj.matrix_world)
