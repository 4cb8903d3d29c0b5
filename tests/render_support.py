"""Helpers for the rendering tests: run code in a fresh Blender (a bpy subprocess) with the
extension loaded as package ``nimble_hand``; the code's last stdout line is JSON."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from nimble_addon.png_io import read_png, write_png

ROOT = Path(__file__).resolve().parents[1]
RUN_CLI = ROOT / "rendering" / "run_cli.py"

PRELUDE = f"""
import sys, json
sys.path.insert(0, {str(ROOT / 'rendering')!r})
from run_cli import load_extension
ext = load_extension()
import bpy
"""


def _env(tmp_user=None):
    env = dict(os.environ)
    env.setdefault("BLENDER_USER_RESOURCES", str(tmp_user or "/tmp/nimble_test_user"))
    return env


EPILOGUE = """
from run_cli import exit_process
exit_process(0)
"""


def run_blender(code, timeout=600):
    """Run ``code`` after PRELUDE (``ext`` = the extension, ``bpy`` imported) in a fresh
    process; returns (CompletedProcess, parsed JSON of the last stdout line or None)."""
    src = PRELUDE + textwrap.dedent(code) + EPILOGUE
    res = subprocess.run(["nice", "-n", "5", sys.executable, "-c", src], capture_output=True,
                         text=True, timeout=timeout, env=_env())
    data = None
    lines = [ln for ln in res.stdout.splitlines() if ln.strip()]
    if lines:
        try:
            data = json.loads(lines[-1])
        except ValueError:
            data = None
    return res, data


def run_cli(*args, timeout=600):
    """``python rendering/run_cli.py args...`` (the plain-Python form of the CLI)."""
    return subprocess.run(["nice", "-n", "5", sys.executable, str(RUN_CLI), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=_env())


def png_rgb(path):
    """(H, W, 3) float in [0, 1] of an 8-bit PNG (a render), top row first."""
    return read_png(path)[..., :3] / 255.0


def write_solid_png(path, rgb, size):
    """A PNG of one colour ``rgb`` (3 floats in [0, 1]) and ``size`` (width, height)."""
    w, h = size
    colour = np.rint(np.clip(rgb, 0.0, 1.0) * 255).astype(np.uint8)
    write_png(path, np.broadcast_to(colour, (h, w, 3)).copy())
