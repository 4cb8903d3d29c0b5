"""Shared Blender-side test helpers: build the extension zip once per session, install and
enable it in this process (bpy can be imported once per process), and run scripts in fresh
Blender processes.

Use from a test module with ``from blender_helpers import addon, addon_zip, ...`` (the names
are pytest fixtures)."""

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYTHON = sys.executable
def _blender_ext():
    """Blender's extension builder inside the running interpreter's bpy wheel (its folder is
    named after the Blender version: bpy/5.0, bpy/4.5, bpy/4.2)."""
    for prefix in (Path(sys.prefix), Path(PYTHON).resolve().parents[1], ROOT / ".venv"):
        hits = sorted((prefix / "lib" / "python3.11" / "site-packages" / "bpy").glob(
            "[0-9]*.[0-9]*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return hits[-1]
    return (ROOT / ".venv/lib/python3.11/site-packages/bpy/5.0/scripts/addons_core/bl_pkg/cli"
            / "blender_ext.py")


BLENDER_EXT = _blender_ext()
MODULE = "bl_ext.user_default.nimble_hand"


def bpy_available():
    try:
        import importlib.util

        return importlib.util.find_spec("bpy") is not None
    except ValueError:
        return True


requires_bpy = pytest.mark.skipif(
    not bpy_available(), reason="bpy (Blender as a module) is not installed"
)


def build_zip(out_dir):
    """Build the extension zip from the repository with Blender's extension builder."""
    out = Path(out_dir) / "nimble_hand.zip"
    proc = subprocess.run(
        [PYTHON, str(BLENDER_EXT), "build", "--source-dir", str(ROOT), "--output-filepath",
         str(out)],
        capture_output=True, text=True, timeout=300,
    )
    if proc.returncode != 0 or not out.is_file():
        raise RuntimeError(f"extension build failed:\n{proc.stdout}\n{proc.stderr}")
    return out


def install_and_enable(zip_path):
    """In this process (bpy importable): install the zip into the user_default repository
    and enable it; returns the add-on's module."""
    import importlib

    import bpy

    if MODULE not in bpy.context.preferences.addons:
        result = bpy.ops.extensions.package_install_files(
            filepath=str(zip_path), repo="user_default", enable_on_install=True)
        if result != {"FINISHED"}:
            raise RuntimeError(f"package_install_files: {result}")
    return importlib.import_module(MODULE)


@pytest.fixture(scope="session")
def addon_zip(tmp_path_factory):
    return build_zip(tmp_path_factory.mktemp("nimble_zip"))


@pytest.fixture(scope="session")
def addon(addon_zip):
    """The installed, enabled extension module (``bl_ext.user_default.nimble_hand``)."""
    if not bpy_available():
        pytest.skip("bpy is not installed")
    return install_and_enable(addon_zip)


@pytest.fixture(scope="session")
def toy_packaged_file(toy_official_folder, tmp_path_factory):
    """A packaged-format (.npz) copy of the toy model, with a pose library and a semantic
    shape regressor added."""
    sys.path.insert(0, str(ROOT))
    import nimble_addon
    from rig_models import toy_with_metadata

    model = toy_with_metadata(toy_official_folder)
    return nimble_addon.save_packaged(model, tmp_path_factory.mktemp("toy_packaged") / "toy.npz")


def packaged_model_available():
    return (ROOT / "nimble_addon" / "data" / "nimble_model.npz").is_file()


requires_packaged = pytest.mark.skipif(
    not packaged_model_available(),
    reason="the packaged model nimble_addon/data/nimble_model.npz is not built yet",
)


def run_fresh_blender(script, *, zip_path, args=(), timeout=240, user_dir=None):
    """Run ``script`` (Python source) in a fresh interpreter with bpy, after installing and
    enabling the extension from ``zip_path`` in a fresh (or given) Blender user folder.

    The script sees ``ADDON`` (the module), ``ARGS`` (list of str) and ``emit(obj)``, which
    records a JSON result. Returns the list of emitted objects; raises with the output on
    failure."""
    user_dir = user_dir or tempfile.mkdtemp(prefix="nimble_fresh_user_")
    prelude = textwrap.dedent(f"""
        import json, os, sys
        os.environ["BLENDER_USER_RESOURCES"] = {str(user_dir)!r}
        sys.path.insert(0, {str(ROOT / 'tests')!r})
        import bpy
        from blender_helpers import install_and_enable
        ADDON = install_and_enable({str(zip_path)!r})
        ARGS = json.loads({json.dumps(json.dumps(list(args)))})
        def emit(obj):
            print("@@RESULT@@" + json.dumps(obj), flush=True)
    """)
    env = dict(os.environ)
    env["BLENDER_USER_RESOURCES"] = str(user_dir)
    epilogue = (f"\nsys.path.insert(0, {str(ROOT / 'rendering')!r})\n"
                "from run_cli import exit_process\nexit_process(0)\n")
    proc = subprocess.run([PYTHON, "-c", prelude + textwrap.dedent(script) + epilogue],
                          capture_output=True,
                          text=True, timeout=timeout, env=env, cwd=str(ROOT))
    results = [json.loads(line[len("@@RESULT@@"):]) for line in proc.stdout.splitlines()
               if line.startswith("@@RESULT@@")]
    if proc.returncode != 0:
        raise RuntimeError(f"fresh Blender script failed ({proc.returncode}):\n"
                           f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return results


# --------------------------------------------------------------------------- in-process helpers
def rig(addon, name):
    """A submodule of the installed add-on's ``rig`` package (e.g. ``rig(addon, "params")``)."""
    import importlib

    return importlib.import_module(f"{addon.__name__}.rig.{name}")


def clear_scene():
    """Remove every object and orphan datablock (keeps preferences and add-ons)."""
    import bpy

    if bpy.context.mode != "OBJECT" and bpy.context.view_layer.objects.active is not None:
        bpy.ops.object.mode_set(mode="OBJECT")
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)
    for coll in (bpy.data.meshes, bpy.data.armatures, bpy.data.materials, bpy.data.actions):
        for block in list(coll):
            if block.users == 0:
                coll.remove(block)
    bpy.data.orphans_purge(do_recursive=True)
    bpy.context.scene.frame_set(1)


@pytest.fixture
def bpy_clean(addon):
    """bpy with an empty scene, before and after the test."""
    import bpy

    clear_scene()
    yield bpy
    clear_scene()


def add_hand(bpy, path, **kw):
    """Add a hand from the model at ``path`` (operator keywords ``kw``); its armature."""
    assert bpy.ops.nimble.add_hand(model_path=str(path), **kw) == {"FINISHED"}
    return bpy.context.view_layer.objects.active


def model_from_blender(co):
    """(n, 3) Blender metres -> model millimetres (inverse of MODEL_TO_BLENDER)."""
    import numpy as np

    m = np.asarray(MODEL_TO_BLENDER_LIST)
    return (np.asarray(co) - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T


MODEL_TO_BLENDER_LIST = [[0.001, 0.0, 0.0, 0.0], [0.0, 0.0, -0.001, 0.0],
                         [0.0, 0.001, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]


def geometry_errors(addon, arm, reference):
    """{tissue: max |evaluated - reference| in mm}: evaluated vertices of each tissue mapped
    through MODEL_TO_BLENDER and ``nimble_vertex`` against ``reference`` (V, 3) model mm."""
    import numpy as np

    import nimble_addon

    assert np.allclose(nimble_addon.MODEL_TO_BLENDER, MODEL_TO_BLENDER_LIST)
    out = {}
    for tissue, (idx, co) in rig(addon, "params").evaluated_vertices(arm).items():
        out[tissue] = float(np.abs(model_from_blender(co) - reference[idx]).max())
    return out


def snapshot_scene():
    """A comparable description of everything a build could create or change."""
    import bpy

    vl = bpy.context.view_layer
    return {
        "objects": sorted(o.name for o in bpy.data.objects),
        "scene_objects": sorted(o.name for o in bpy.context.scene.objects),
        "meshes": sorted(m.name for m in bpy.data.meshes),
        "armatures": sorted(a.name for a in bpy.data.armatures),
        "materials": sorted(m.name for m in bpy.data.materials),
        "actions": sorted(a.name for a in bpy.data.actions),
        "shape_keys": sorted(k.name for k in bpy.data.shape_keys),
        "collections": sorted(c.name for c in bpy.data.collections),
        "active": vl.objects.active.name if vl.objects.active else None,
        "selected": sorted(o.name for o in vl.objects if o.select_get()),
        "mode": bpy.context.mode,
    }
