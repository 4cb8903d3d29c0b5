"""The HDR environment maps: reproducible from scripts/make_hdris.py, small, half-float
equirectangular, physically sensible, and their metadata matches the pixels."""

import json
import subprocess
import sys

import numpy as np
import pytest

from render_support import ROOT

HDRI = ROOT / "hdri"


def test_maps_are_reproducible_by_the_tool():
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_hdris.py"), "--check"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "max |difference| = 0.0" in res.stdout


def test_maps_are_small_half_float_equirectangular():
    import OpenEXR

    cat = json.loads((HDRI / "hdri.json").read_text())
    assert set(cat) >= {"studio", "outdoor", "interior"}
    total = {"synthetic": 0, "photo": 0}
    for name, info in cat.items():
        path = HDRI / info["file"]
        kind = info.get("kind", "synthetic")
        total[kind] += path.stat().st_size
        assert path.stat().st_size < 1_500_000
        with OpenEXR.File(str(path)) as f:
            rgb = f.channels()["RGB"].pixels
        size = (512, 1024, 3) if kind == "synthetic" else (256, 512, 3)
        assert rgb.shape == size and rgb.dtype == np.float16
        assert np.all(np.isfinite(rgb)) and rgb.min() >= 0
        assert info["strength"] > 0
    assert total["synthetic"] < 3_000_000
    assert total["photo"] < 10_000_000
    assert sum(1 for i in cat.values() if i.get("kind") == "photo") == 18


def test_photographed_maps_are_credited_and_calibrated_from_their_pixels():
    import OpenEXR

    from nimble_addon import lighting

    cat = json.loads((HDRI / "hdri.json").read_text())
    for name, info in cat.items():
        if info.get("kind") != "photo":
            continue
        assert "Poly Haven" in info["source"] and info["licence"] == "CC0-1.0"
        with OpenEXR.File(str(HDRI / info["file"])) as f:
            rgb = f.channels()["RGB"].pixels.astype(np.float64)
        stats = lighting.map_stats(rgb)
        assert stats["strength"] == pytest.approx(info["strength"], rel=1e-4)
        assert np.allclose(stats["white_balance"], info["white_balance"], atol=1e-4)
        # No broken sun left: the brightest pixels are not one saturated channel.
        top = rgb.reshape(-1, 3)[np.argsort(rgb.max(axis=-1).ravel())[-5:]]
        assert (top.min(axis=1) > 0.05 * top.max(axis=1)).all(), name
    for doc in (ROOT / "README.md", ROOT / "nimble_addon/data/THIRD_PARTY_LICENSES.md"):
        assert "@pmndrs/assets" in doc.read_text(), doc


def test_photographed_maps_are_reproducible_by_the_tool():
    """Needs the npm package (npm pack, network): skipped when npm is unavailable."""
    import shutil

    if shutil.which("npm") is None:
        pytest.skip("npm is not installed")
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "convert_pmndrs_hdris.py"),
                          "--check"], capture_output=True, text=True, timeout=600)
    if res.returncode != 0 and "npm pack failed" in res.stderr:
        pytest.skip("npm pack failed (offline?)")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "18 maps identical" in res.stdout


def test_white_balance_neutralizes_a_tinted_map():
    from nimble_addon import lighting

    rng = np.random.default_rng(0)
    grey = rng.uniform(0.2, 3.0, (32, 64, 1)) * np.ones(3)
    tint = np.array([1.4, 1.0, 0.6])
    gains = np.asarray(lighting.white_balance_gains(grey * tint))
    ratio = gains * tint
    assert np.allclose(ratio / ratio[1], 1.0, atol=1e-9)
    # The map's luminance is unchanged, and the calibrated strength follows the map's scale.
    mean = (grey * tint).mean(axis=(0, 1))
    assert (gains * mean) @ lighting.LUMINANCE == pytest.approx(mean @ lighting.LUMINANCE,
                                                                rel=0.05)
    s1, _, _ = lighting.calibrated_strength(grey * tint)
    s2, _, _ = lighting.calibrated_strength(3.0 * grey * tint)
    assert s1 == pytest.approx(3.0 * s2)


def test_outdoor_sun_is_where_the_metadata_says():
    """Blender's equirectangular convention: u = 0.5 - atan2(y, x) / 2pi, row v = acos(z)/pi."""
    import OpenEXR

    info = json.loads((HDRI / "hdri.json").read_text())["outdoor"]
    with OpenEXR.File(str(HDRI / info["file"])) as f:
        rgb = f.channels()["RGB"].pixels.astype(np.float64)
    lum = rgb @ [0.2126, 0.7152, 0.0722]
    r, c = np.unravel_index(np.argmax(lum), lum.shape)
    theta, phi = (r + 0.5) / 512 * np.pi, (0.5 - (c + 0.5) / 1024) * 2 * np.pi
    d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    assert np.degrees(np.arccos(np.clip(d @ info["sun_direction"], -1, 1))) < 1.5
    # Clear-sky daylight: tens of kilolux of sky, ~100 klx on a plane facing the sun.
    assert 10_000 < info["sky_horizontal_lux"] < 40_000
    assert 60_000 < info["illuminance_max_lux"] < 150_000
