"""The extension zip is built and validated by Blender's tool, installs and enables for real."""

import tomllib
import zipfile

from helpers import ROOT


def test_zip_layout_and_manifest(built_zip):
    names = zipfile.ZipFile(built_zip).namelist()
    assert "__init__.py" in names and "blender_manifest.toml" in names
    assert "core/clip.py" in names and "blender/compat.py" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    manifest = tomllib.loads(zipfile.ZipFile(built_zip).read("blender_manifest.toml").decode())
    assert manifest == tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["id"] == "mobility_addon" and manifest["blender_version_min"] == "4.5.0"
    assert built_zip.name == "mobility_addon-%s.zip" % manifest["version"]


def test_installed_as_extension(addon):
    import bpy

    assert addon.__name__ == "bl_ext.mobility_local.mobility_addon"
    assert addon.__name__ in bpy.context.preferences.addons
    assert bpy.ops.mobility.analyze_clip.idname() == "MOBILITY_OT_analyze_clip"
    assert hasattr(bpy.types, "MOBILITY_PT_main")


def test_disable_and_enable_again(addon):
    import addon_utils
    import bpy

    addon_utils.disable(addon.__name__)
    assert not hasattr(bpy.types.Object, "mobility")
    assert not hasattr(bpy.types, "MOBILITY_PT_main")
    addon_utils.enable(addon.__name__, default_set=True)
    assert hasattr(bpy.types.Object, "mobility")
    assert hasattr(bpy.types, "MOBILITY_PT_main")
