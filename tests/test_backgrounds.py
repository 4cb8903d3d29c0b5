"""Background photographs: the shipped set (files, licences, credits), the draw of a sample's
background among the HDRI, the shipped photos and the user's images, the image processing
(crop, defocus, white balance, exposure match), and end to end on the toy model: a default job
shows shipped photos (annotated with file and licence) and keeps a share of HDRI-only samples,
a user's folder still works, and the extension folder is not written."""

import json
import math

import numpy as np
import pytest

from nimble_addon import backgrounds as nbg
from nimble_addon import dataset as ds
from nimble_addon.capture import LUMINANCE

from render_support import ROOT, png_rgb, run_cli, write_solid_png

LICENCES = ("CC0-1.0", "public domain", "CC-BY-4.0", "CC-BY-SA-3.0", "CC-BY-SA-4.0", "GPL-2+",
            "LGPL-3.0")


def test_shipped_photos_have_files_sources_and_licences():
    cat = nbg.catalogue()
    assert len(cat) >= 30
    total = 0
    credits = (ROOT / "nimble_addon/data/THIRD_PARTY_LICENSES.md").read_text()
    for name, info in cat.items():
        p = nbg.BACKGROUND_DIR / info["file"]
        assert p.is_file() and p.read_bytes()[:2] == b"\xff\xd8", name  # a JPEG
        total += p.stat().st_size
        assert info["licence"].split(" (")[0] in LICENCES, name
        assert info["author"] and info["source"]["package"] and info["source"]["version"]
        assert info["source"]["url"].startswith("https://")
        assert max(info["size"]) <= 768 and 0 < info["mean_luminance"] < 1
        assert f"`{info['file']}`" in credits, name
    assert total <= 4_000_000
    assert [n for n, _ in nbg.shipped()] == sorted(cat)
    if any(i["licence"].startswith("LGPL") for i in cat.values()):
        assert (nbg.BACKGROUND_DIR / "LGPL-3.0.txt").is_file()


def test_background_kinds_follow_the_weights_among_those_present():
    rng = np.random.default_rng(0)
    w = nbg.KIND_DEFAULTS
    got = [nbg.draw_background(rng, w, 10, 0) for _ in range(2000)]
    share_hdri = sum(g is None for g in got) / len(got)
    assert share_hdri == pytest.approx(w["hdri"] / (w["hdri"] + w["photo"]), abs=0.04)
    assert {g["kind"] for g in got if g} == {"photo"}  # no user images: none drawn
    assert all(0 <= g["image"] < 10 and 1 <= g["zoom"] <= 2 for g in got if g)
    both = [nbg.draw_background(rng, w, 10, 3) for _ in range(2000)]
    kinds = [g["kind"] if g else "hdri" for g in both]
    assert kinds.count("user") == pytest.approx(kinds.count("photo"), rel=0.15)
    assert all(g["image"] < 3 for g in both if g and g["kind"] == "user")
    only_user = {"hdri": 0, "photo": 0, "user": 1}
    assert {nbg.draw_background(rng, only_user, 10, 3)["kind"] for _ in range(50)} == {"user"}
    assert nbg.draw_background(rng, only_user, 10, 0) is None  # nothing to show but the map


def test_job_key_background_kinds_is_validated():
    job = ds.parse_job({"samples": 1, "background_kinds": {"hdri": 1, "photo": 0}})
    assert job.background_kind_weights() == {"hdri": 1, "photo": 0, "user": 0.8}
    for bad in ({"sky": 1}, {"hdri": -1}, [1, 2]):
        with pytest.raises(ds.JobError, match="background_kinds"):
            ds.parse_job({"samples": 1, "background_kinds": bad})


def test_default_samples_draw_shipped_photos_and_the_hdri():
    job = ds.parse_job({"samples": 60})
    n = len(nbg.shipped())
    kinds = [(ds.draw_sample(job, i, ["studio"], backgrounds=(n, 0))["background"] or
              {"kind": "hdri"})["kind"] for i in range(60)]
    assert 0 < kinds.count("hdri") < kinds.count("photo")
    # the background comes from the second stream: the rest of the sample is unchanged
    a = ds.draw_sample(job, 3, ["studio"], backgrounds=(n, 0))
    b = ds.draw_sample(job, 3, ["studio"])
    assert np.array_equal(a["theta"], b["theta"]) and a["camera"] == b["camera"]


def test_defocus_grows_with_the_aperture_the_focal_length_and_the_distance():
    s = nbg.defocus_sigma_px
    base = s(50, 4, 0.5, 4, 36, 256)
    assert s(50, 2, 0.5, 4, 36, 256) == pytest.approx(2 * base)
    assert s(85, 4, 0.5, 4, 36, 256) > base
    assert s(50, 4, 0.5, 12, 36, 256) > base > s(50, 4, 0.5, 1.5, 36, 256) > 0
    assert s(50, 4, 0.5, 1.0, 36, 256) == 0  # the focus plane itself is sharp
    assert s(50, 4, 0.5, 4, 36, 512) == pytest.approx(2 * base)
    # a thin lens: c = f^2 / (N (d - f)) (1 - 1/ratio), as the sd of a disc
    c_mm = 50 ** 2 / (4 * (500 - 50)) * 0.75
    assert base == pytest.approx(c_mm / 36 * 256 / (2 * math.sqrt(2)))


def test_blur_keeps_the_mean_and_has_the_asked_spread():
    img = np.zeros((121, 121, 1))
    img[60, 60] = 1.0
    for sigma in (0.6, 2.0, 7.0):
        out = nbg.gaussian_blur(img, sigma)[..., 0]
        assert out.sum() == pytest.approx(1.0)
        y = np.arange(121) - 60
        sd = math.sqrt((out.sum(axis=1) * y ** 2).sum())
        assert sd == pytest.approx(sigma, rel=0.1)


def test_compose_crops_to_the_frame_and_matches_the_luminance():
    rng = np.random.default_rng(1)
    img = rng.uniform(0, 1, (300, 450, 3))
    img[:, :225] *= 0.2  # a dark left half
    draw = {"zoom": 2.0, "centre": [0.0, 0.5], "luminance_ratio": 1.5}
    out, info = nbg.compose(img, (40, 30), draw, 0.1, 1.0, gain_error=[1.1, 1.0, 0.9])
    assert out.shape == (30, 40, 3)
    assert float((out @ LUMINANCE).mean()) == pytest.approx(0.15, rel=1e-6)
    assert info["mean_luminance"] == pytest.approx(0.15, rel=1e-4)
    x0, y0, x1, y1 = info["crop_px"]
    assert (x1 - x0) / (y1 - y0) == pytest.approx(40 / 30) and x0 == 0
    assert (x1 - x0) == pytest.approx(450 / 2 * (40 / 30) / 1.5)  # half the fitting extent
    assert info["white_balance_error"][0] > info["white_balance_error"][2]
    brighter = nbg.compose(img, (40, 30), dict(draw, centre=[1.0, 0.5]), 0.1, 1.0)[1]
    assert brighter["gain"] < info["gain"]  # the same target from a brighter crop


# --------------------------------------------------------------------------- end to end
BASE = {"preset": "preview", "resolution": [40, 40], "cycles_samples": 2,
        "camera_elevation": [20, 60], "margin": 0.2}


def _snapshot(root):
    skip = {".git", "__pycache__", ".pytest_cache", "output", ".venv", "dist"}
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in root.rglob("*")
            if p.is_file() and not any(x in skip for x in p.relative_to(root).parts)}


def _seed_with_both_kinds(n_samples, n_photo):
    """A job seed whose first samples have photo and HDRI backgrounds (the background's own
    stream, as the batch draws it)."""
    from nimble_addon.dataset.sampling import background_stream

    for seed in range(200):
        job = ds.parse_job({"samples": n_samples, "seed": seed})
        kinds = [nbg.draw_background(background_stream(job, i), job.background_kind_weights(),
                                     n_photo, 0) for i in range(n_samples)]
        if any(k is None for k in kinds) and any(k is not None for k in kinds):
            return seed, kinds
    raise AssertionError("no seed mixes both kinds")


@pytest.fixture(scope="module")
def background_jobs(toy_official_folder, tmp_path_factory):
    d = tmp_path_factory.mktemp("bg")
    (d / "mine").mkdir()
    write_solid_png(d / "mine" / "blue.png", (0.05, 0.05, 0.9), (60, 40))
    seed, kinds = _seed_with_both_kinds(3, len(nbg.shipped()))
    jobs = {
        "default": dict(BASE, samples=3, seed=seed, model=str(toy_official_folder)),
        "mine": dict(BASE, samples=1, seed=seed, model=str(toy_official_folder),
                     backgrounds=[str(d / "mine")],
                     background_kinds={"hdri": 0, "photo": 0}),
    }
    before = _snapshot(ROOT)
    outs = {}
    for name, job in jobs.items():
        (d / f"{name}.json").write_text(json.dumps(job))
        res = run_cli("batch", "--job", d / f"{name}.json", "--out", d / name)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        outs[name] = d / name
    return outs, kinds, before, _snapshot(ROOT)


def test_a_default_job_shows_shipped_photos_and_keeps_hdri_samples(background_jobs):
    outs, kinds, before, after = background_jobs
    cat = nbg.catalogue()
    names = [n for n, _ in nbg.shipped()]
    for i, drawn in enumerate(kinds):
        bg = json.loads((outs["default"] / f"{i:06d}.json").read_text())["background"]
        if drawn is None:
            assert bg == {"kind": "hdri"}
            continue
        assert bg["kind"] == "photo" and bg["name"] == names[drawn["image"]]
        info = cat[bg["name"]]
        assert bg["file"] == f"backgrounds/{info['file']}" and (ROOT / bg["file"]).is_file()
        assert bg["licence"] == info["licence"] and bg["source"] == info["source"]
        assert bg["blur_px"] > 0 and bg["gain"] > 0 and len(bg["crop_px"]) == 4
        assert bg["mean_luminance"] == pytest.approx(
            bg["luminance_ratio"] * bg["reference_luminance"], rel=1e-3)
    assert before == after  # nothing written into the extension


def test_a_users_background_folder_still_works(background_jobs):
    outs = background_jobs[0]
    bg = json.loads((outs["mine"] / "000000.json").read_text())["background"]
    assert bg["kind"] == "user" and bg["file"].endswith("blue.png")
    rgb = png_rgb(outs["mine"] / "000000.png")
    corners = np.concatenate([rgb[:3, :3].reshape(-1, 3), rgb[-3:, -3:].reshape(-1, 3)])
    assert (corners[:, 2] > 2 * corners[:, 0]).mean() > 0.8  # blue, not the map
