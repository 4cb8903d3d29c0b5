"""The extension: Blender's builder validates and builds the zip; it installs and enables in a
fresh Blender (a subprocess, because bpy can be imported only once per process)."""

import json
import os
import subprocess
import sys
import textwrap
import zipfile

import pytest

from extension_zip import ROOT, build_extension_zip, run_ext

MAX_ZIP_BYTES = 50 * 1024 * 1024


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory):
    return build_extension_zip(tmp_path_factory.mktemp("ext"))


def test_manifest_is_valid_and_says_what_we_need():
    import tomllib

    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["id"] == "nimble_hand"
    assert manifest["blender_version_min"] == "4.5.0"  # 4.2 lacks the Manifold boolean (README)
    assert manifest["license"]
    assert "/tests/" in manifest["build"]["paths_exclude_pattern"]
    res = run_ext("validate", ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_zip_is_small_and_holds_no_tests_or_dev_files(extension_zip):
    assert extension_zip.stat().st_size < MAX_ZIP_BYTES
    names = zipfile.ZipFile(extension_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert "nimble_addon/model.py" in names
    for bad in ("tests/", "benchmarks/", ".ci/", ".venv/", ".git/", "scripts/", "docs/",
                "nimble_addon/build/"):
        assert not any(n.startswith(bad) for n in names), bad
    assert not any(n.endswith(".pyc") or "__pycache__" in n for n in names)
    # no hidden top-level entries: a worktree's .git file, tool caches
    assert not [n for n in names if n.startswith(".")], [n for n in names if n.startswith(".")]
    res = run_ext("validate", extension_zip)
    assert res.returncode == 0, res.stdout + res.stderr


def test_root_init_imports_without_bpy():
    code = (
        "import sys, importlib.util; sys.modules['bpy'] = None\n"  # any bpy import fails
        "spec = importlib.util.spec_from_file_location("
        f"'nimble_hand', {str(ROOT / '__init__.py')!r},"
        f" submodule_search_locations=[{str(ROOT)!r}])\n"
        "m = importlib.util.module_from_spec(spec); sys.modules['nimble_hand'] = m\n"
        "spec.loader.exec_module(m)\n"
        "assert callable(m.register) and callable(m.unregister) and callable(m.cli_main)\n"
        "import nimble_hand.nimble_addon as core; print(len(core.JOINT_NAMES))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "25"


def test_zip_installs_and_enables_in_a_fresh_blender(extension_zip, tmp_path):
    script = textwrap.dedent(f"""
        import json, os, sys
        os.environ["BLENDER_USER_RESOURCES"] = {str(tmp_path / 'user')!r}
        import bpy, addon_utils
        res = bpy.ops.extensions.package_install_files(
            filepath={str(extension_zip)!r}, repo="user_default", enable_on_install=True)
        name = "bl_ext.user_default.nimble_hand"
        import importlib
        core = importlib.import_module(name + ".nimble_addon")
        print(json.dumps({{
            "result": sorted(res),
            "enabled": name in bpy.context.preferences.addons,
            "has_core": len(core.BONE_NAMES) == 20 and callable(core.load_model),
            "installed_tests": os.path.isdir(os.path.join(bpy.utils.user_resource("EXTENSIONS"),
                                                          "user_default", "nimble_hand", "tests")),
            # the bundled OpenEXR wheel, unpacked where a stock Blender imports it from
            "bundled_openexr": any(
                n.lower().startswith("openexr")
                for d, _, files in os.walk(bpy.utils.user_resource("EXTENSIONS", path=".local"))
                for n in files + [os.path.basename(d)]),
        }}))
    """)
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads(res.stdout.strip().splitlines()[-1])
    assert report == {"result": ["FINISHED"], "enabled": True, "has_core": True,
                      "installed_tests": False, "bundled_openexr": True}
