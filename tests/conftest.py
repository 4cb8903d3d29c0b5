"""Test set-up: the repository root on sys.path (for ``import nimble_addon``), and Blender's
user folders in a temporary directory so tests never touch (or depend on) the user's own."""

import os
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

# Must be set before bpy is first imported by any test module.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="nimble_blender_user_"))


@pytest.fixture(scope="session")
def toy_official_folder(tmp_path_factory):
    """The toy model written in the authors' layout (quirks on, with textures)."""
    from toy_model import write_toy_official

    return write_toy_official(tmp_path_factory.mktemp("toy_official"), seed=0)


@pytest.fixture(scope="session")
def model():
    """The packaged model, loaded once (tests that need another define their own ``model``)."""
    from nimble_addon import PACKAGED_MODEL_PATH, load_model

    if not PACKAGED_MODEL_PATH.is_file():
        pytest.skip(f"packaged model not built ({PACKAGED_MODEL_PATH}); run "
                    "python -m nimble_addon.build")
    return load_model()
