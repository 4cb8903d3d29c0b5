"""The realism benchmark's own geometry: which face of the hand a camera sees, and box overlap.
(The detector itself runs in its own venv and is not part of the suite.)"""

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_realism  # noqa: E402

import nimble_addon  # noqa: E402
from nimble_addon import keypoints21  # noqa: E402


@pytest.fixture(scope="module")
def hands():
    model = nimble_addon.load_model()
    flat = keypoints21(model.forward(pose_aa=model.pose_presets["flat"]).joints[0])
    fist = keypoints21(model.forward(pose_aa=model.pose_presets["fist"]).joints[0])
    return flat, fist


def camera_at(eye, target):
    """An OpenCV world-to-camera (4, 4) at ``eye`` looking at ``target``."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    w2c = np.eye(4)
    w2c[:3, :3] = R
    w2c[:3, 3] = -R @ eye
    return w2c.tolist()


def test_view_follows_the_side_the_fingers_curl_towards(hands):
    flat, fist = hands
    centre = flat[[0, 5, 9, 13, 17]].mean(0)
    # Fingers curl towards the palm: the palm side is where the fist's fingertips went.
    palm_dir = (fist[[8, 12, 16, 20]] - flat[[8, 12, 16, 20]]).mean(0)
    along = (flat[9] - flat[0]) / np.linalg.norm(flat[9] - flat[0])
    palm_dir -= (palm_dir @ along) * along  # the curl also pulls the tips towards the wrist
    palm_dir /= np.linalg.norm(palm_dir)
    for eye, want in ((centre + 400 * palm_dir, "palm"), (centre - 400 * palm_dir, "back")):
        rec = {"keypoints_3d": flat.tolist(), "camera": {"world_to_camera": camera_at(eye, centre)}}
        assert bench_realism.view_of(rec, {}) == want
        # A left hand is the mirror image: the same camera then sees the other face.
        mirrored = flat * [1, 1, -1]
        eye_m = eye * [1, 1, -1]
        rec_left = {"keypoints_3d": mirrored.tolist(), "side": "left",
                    "camera": {"world_to_camera": camera_at(eye_m, centre * [1, 1, -1])}}
        assert bench_realism.view_of(rec_left, {}) == want


def test_iou_of_boxes():
    assert bench_realism.iou((0, 0, 10, 10), (0, 0, 10, 10)) == pytest.approx(1.0)
    assert bench_realism.iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(1 / 3)
    assert bench_realism.iou((0, 0, 1, 1), (2, 2, 3, 3)) == 0.0
