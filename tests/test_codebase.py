"""Codebase rules, checked on the source: naming, tooltips, no bare except, core without bpy."""

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT

PACKAGE = ROOT / "mobility_addon"
SOURCES = sorted(PACKAGE.rglob("*.py")) + sorted((ROOT / "scripts").glob("*.py"))
PROPERTY_FUNCS = {
    "BoolProperty",
    "IntProperty",
    "FloatProperty",
    "StringProperty",
    "EnumProperty",
    "PointerProperty",
    "CollectionProperty",
    "FloatVectorProperty",
    "IntVectorProperty",
    "BoolVectorProperty",
}


def parsed(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def bpy_classes(tree, base_suffix):
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            bases = [ast.unparse(b) for b in node.bases]
            if any(b.endswith(base_suffix) for b in bases):
                yield node


def class_attr(node, name):
    for stmt in node.body:
        if isinstance(stmt, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == name for t in stmt.targets
        ):
            return stmt.value
    return None


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_bare_except(path):
    bare = [
        n.lineno
        for n in ast.walk(parsed(path))
        if isinstance(n, ast.ExceptHandler) and n.type is None
    ]
    assert not bare, "bare except at lines %s" % bare


def test_core_never_imports_bpy():
    for path in (PACKAGE / "core").rglob("*.py"):
        for node in ast.walk(parsed(path)):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
                if node.level and (node.module or "").startswith("blender"):
                    names.append("bpy")
            bad = [n for n in names if n.split(".")[0] in ("bpy", "mathutils", "bpy_extras")]
            assert not bad, "%s imports %s" % (path.name, bad)


BLOCK_BLENDER = """
import importlib, pkgutil, sys

class Refuse:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("bpy", "mathutils", "bpy_extras", "gpu"):
            raise ImportError("no Blender here: " + name)

sys.meta_path.insert(0, Refuse())
import mobility_addon.core as core
names = [m.name for m in pkgutil.iter_modules(core.__path__)]
for name in names:
    importlib.import_module("mobility_addon.core." + name)
print(len(names))
"""


def test_every_core_module_imports_without_blender():
    """In a Python whose Blender modules cannot be imported, the package and its whole core do."""
    proc = subprocess.run(
        [sys.executable, "-c", BLOCK_BLENDER], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) == len(list((PACKAGE / "core").glob("*.py"))) - 1  # __init__


def test_only_blender_layer_imports_bpy():
    allowed = {PACKAGE / "blender", PACKAGE / "__init__.py"}
    for path in PACKAGE.rglob("*.py"):
        if any(path == a or a in path.parents for a in allowed):
            continue
        src = path.read_text(encoding="utf-8")
        assert "import bpy" not in src, path


BLENDER_MODULES = {"bpy", "bpy_extras", "mathutils", "gpu", "gpu_extras", "blf"}


def test_every_blender_module_is_glue():
    """A module of blender/ touches Blender (imports its API) or composes modules that do; one
    that does neither is numpy logic and belongs in core."""
    for path in sorted((PACKAGE / "blender").glob("*.py")):
        if path.name == "__init__.py":
            continue
        uses_blender = False
        for node in ast.walk(parsed(path)):
            if isinstance(node, ast.Import):
                uses_blender |= any(a.name.split(".")[0] in BLENDER_MODULES for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                top = (node.module or "").split(".")[0]
                uses_blender |= (node.level == 0 and top in BLENDER_MODULES) or (
                    node.level == 1  # a sibling in blender/
                )
        assert uses_blender, "%s never uses Blender: move it to core" % path.name


def test_operator_and_panel_naming_and_tooltips():
    operators = panels = 0
    for path in PACKAGE.rglob("*.py"):
        tree = parsed(path)
        # module classes with a poll() of their own, which operators may inherit it from
        polled = {
            n.name
            for n in tree.body
            if isinstance(n, ast.ClassDef)
            and any(isinstance(f, ast.FunctionDef) and f.name == "poll" for f in n.body)
        }
        for node in bpy_classes(tree, "Operator"):
            operators += 1
            assert node.name.startswith("MOBILITY_OT_"), node.name
            idname = class_attr(node, "bl_idname")
            assert idname is not None and idname.value == "mobility." + node.name[12:]
            assert class_attr(node, "bl_description") is not None, node.name + " tooltip"
            options = class_attr(node, "bl_options")
            if options is not None and "UNDO" in ast.unparse(options):
                assert "REGISTER" in ast.unparse(options)
            bases = {b.id for b in node.bases if isinstance(b, ast.Name)}
            assert node.name in polled or bases & polled, node.name + " has no poll()"
        for node in bpy_classes(tree, "Panel"):
            panels += 1
            assert node.name.startswith("MOBILITY_PT_"), node.name
    assert operators >= 1 and panels >= 1


def test_every_property_has_name_and_description():
    count = 0
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(parsed(path)):
            if isinstance(node, ast.Call) and ast.unparse(node.func).split(".")[-1] in (
                PROPERTY_FUNCS
            ):
                count += 1
                keys = {k.arg for k in node.keywords}
                assert {"name", "description"} <= keys, "%s:%d" % (path.name, node.lineno)
    assert count > 10


def _is_poll_call(node) -> bool:
    """A call of another poll (``_armature_poll(...)``, ``super().poll(...)``)."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
        node = node.operand
    if not isinstance(node, ast.Call):
        return False
    name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
    return name == "poll" or (name.startswith("_") and name.endswith("_poll"))


def _unexplained_refusals(func) -> list[int]:
    """Lines where a poll can return something other than True without having said why
    (poll_message_set earlier in the same branch) or passing on another poll's answer."""
    found = []

    def says_why(stmt) -> bool:
        return any(
            isinstance(n, ast.Call) and getattr(n.func, "attr", "") == "poll_message_set"
            for n in ast.walk(stmt)
        )

    def walk(block, test):
        said = False
        for stmt in block:
            if isinstance(stmt, ast.If):
                walk(stmt.body, stmt.test)
                walk(stmt.orelse, None)
            elif isinstance(stmt, ast.Return):
                value = stmt.value
                accepts = isinstance(value, ast.Constant) and value.value is True
                passed_on = _is_poll_call(value) or (
                    isinstance(value, ast.Constant) and test is not None and _is_poll_call(test)
                )
                if not (accepts or said or passed_on):
                    found.append(stmt.lineno)
            else:
                said |= says_why(stmt)

    walk(func.body, None)
    return found


def test_every_refusing_poll_says_why():
    """Each way an operator's poll (or a poll helper) can refuse sets the message the user
    sees in the greyed-out button's tooltip."""
    polls = 0
    for path in sorted((PACKAGE / "blender").glob("*.py")):
        tree = parsed(path)
        funcs = [
            f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name.endswith("_poll")
        ]
        for node in ast.walk(tree):  # operators and their mixins (panels cannot say why)
            panel = isinstance(node, ast.ClassDef) and (
                "Panel" in ast.unparse(node.bases) or class_attr(node, "bl_space_type")
            )
            if isinstance(node, ast.ClassDef) and not panel:
                funcs += [
                    f for f in node.body if isinstance(f, ast.FunctionDef) and f.name == "poll"
                ]
        for func in funcs:
            polls += 1
            lines = _unexplained_refusals(func)
            assert not lines, "%s:%s refuses without poll_message_set" % (path.name, lines)
    assert polls > 10


def test_the_poll_check_sees_a_silent_refusal():
    silent = ast.parse("def poll(cls, context):\n    return context.active_object is not None\n")
    explained = ast.parse(
        "def poll(cls, context):\n    if not context.active_object:\n"
        "        cls.poll_message_set('Select an object')\n        return False\n    return True\n"
    )
    assert _unexplained_refusals(silent.body[0]) == [2]
    assert _unexplained_refusals(explained.body[0]) == []


def test_ruff_is_clean():
    ruff = shutil.which("ruff") or str(Path(sys.executable).parent / "ruff")
    if not Path(ruff).exists():
        pytest.skip("ruff is not installed in this environment (it is in .venv)")
    for args in (["check", "."], ["format", "--check", "."]):
        proc = subprocess.run([ruff, *args], cwd=ROOT, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr


def test_pyright_finds_no_error_in_core():
    """core is typed: pyright in standard mode (pyproject's [tool.pyright]) reports 0 errors."""
    pyright = Path(sys.executable).parent / "pyright"
    if not pyright.exists():
        pytest.skip("pyright is not installed in this environment (it is in .venv)")
    proc = subprocess.run(
        [str(pyright), "--outputjson"], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    found = json.loads(proc.stdout)
    errors = [
        "%s:%d %s" % (d["file"], d["range"]["start"]["line"] + 1, d["message"].splitlines()[0])
        for d in found["generalDiagnostics"]
        if d["severity"] == "error"
    ]
    assert not errors, "\n".join(errors)
    assert found["summary"]["filesAnalyzed"] >= 30  # the whole of core was checked


def test_tests_share_through_helpers_not_each_other():
    """What tests share lives in helpers.py (and conftest.py's fixtures): no test module
    imports another, so each can run alone and none depends on another's internals."""
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        for node in ast.walk(parsed(path)):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            assert not [n for n in names if n.startswith("test_")], path.name
