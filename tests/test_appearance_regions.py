"""Nails and creases of the appearance model: the nail regions exist in the UV layout and are
glossier (lower roughness) than the skin around them; creases stay a darker fold of the same
skin (at least half its albedo) on the darkest skin; nails stand out from the skin."""

import numpy as np
import pytest

pytest.importorskip("scipy")
pytest.importorskip("colour")

from nimble_addon.build.appearance import builder, contrast
from nimble_addon.build.appearance import population as pop
from nimble_addon.build.appearance.mesh_inputs import from_packaged
from nimble_addon.loading import PACKAGED_MODEL_PATH, load_model

RES = 256


def roughness(spec_level):
    """The skin material's roughness for a spec level (rendering/material.py's Map Range)."""
    return 0.6 + (0.2 - 0.6) * spec_level


@pytest.fixture(scope="module")
def geometry():
    if not PACKAGED_MODEL_PATH.is_file():
        pytest.skip("the packaged model is not built")
    r, an, regions = builder.geometry(from_packaged(), RES)
    return r, an, regions, contrast.contrast_masks(an, regions, r.mask)


def test_nail_regions_exist_on_every_finger(geometry):
    r, an, regions, masks = geometry
    from nimble_addon.build.appearance.anatomy import DISTAL_BONES

    for b in DISTAL_BONES:
        on = (an.bone == b) & r.mask
        assert (regions["nail"][on] > 0.9).sum() > 8, f"no nail plate on bone {b}"
        assert (regions["free_edge"][on] > 0.25).any() and (regions["lunula"][on] > 0.25).any()
        assert (regions["nail_fold"][on] > 0.5).any()
    assert masks["nail"].sum() > 100 and masks["nail_skin"].sum() > 100


def _downsample(img, res):
    s = img.shape[0] // res
    return img.reshape(res, s, res, s, -1).mean((1, 3))


def test_packaged_nails_are_glossier_than_the_skin_around_them(geometry):
    r, an, regions, masks = geometry
    model = load_model()
    rng = np.random.default_rng(0)
    alphas = [np.zeros(10)] + [np.clip(rng.normal(size=10), -2.5, 2.5) for _ in range(3)]
    for alpha in alphas:
        spec = _downsample(model.textures(alpha)["spec"][0], RES)[..., 0]
        rough = roughness(spec)
        assert rough[masks["nail"]].mean() < rough[masks["nail_skin"]].mean() - 0.1, alpha


@pytest.fixture(scope="module")
def darkest_and_lightest(geometry):
    """Maps of the population's darkest and lightest hands (by dorsal melanin) at RES²."""
    r, an, regions, masks = geometry
    people = pop.sample_population(42, 0)
    ctx = pop.build_context(r, an, regions, 0)
    order = sorted(range(len(people)), key=lambda i: people[i]["melanin"])
    return {k: pop.hand_maps(ctx, people[i]) for k, i in (("light", order[0]), ("dark", order[-1]))}


def test_creases_stay_at_least_half_the_adjacent_skin_on_the_darkest_hand(geometry,
                                                                         darkest_and_lightest):
    masks = geometry[3]
    for kind, maps in darkest_and_lightest.items():
        c = contrast.feature_contrast(maps["diffuse"], masks)
        assert 0.5 <= c["crease"] < 1.0, (kind, c)


def test_nails_stand_out_from_dark_skin(geometry, darkest_and_lightest):
    masks = geometry[3]
    c = contrast.feature_contrast(darkest_and_lightest["dark"]["diffuse"], masks)
    assert c["nail"] > 1.15  # the pink nail bed and the white free edge read on dark skin


def test_packaged_creases_on_dark_appearances(geometry):
    """At α far along the darkening direction of component 0 (and random others), the
    packaged model's creases stay at least half the adjacent palm's albedo."""
    model = load_model()
    masks = geometry[3]
    d = model.textures_space["diffuse"]
    sign = -1.0 if d.basis[0].mean() > 0 else 1.0  # which way component 0 darkens
    rng = np.random.default_rng(1)
    for _ in range(3):
        alpha = np.clip(rng.normal(size=10), -2.5, 2.5)
        alpha[0] = 2.5 * sign
        diff = _downsample(model.textures(alpha)["diffuse"][0], RES)
        c = contrast.feature_contrast(diff, masks)
        assert c["crease"] >= 0.5, (alpha, c)


def test_nail_plates_carry_no_skin_micro_relief(geometry):
    """Pores, fine wrinkles and knuckle folds stop at the nail plate (only its own ridges)."""
    from nimble_addon.build.appearance import relief as rf

    r, an, regions, masks = geometry
    layers = rf.build_layers(r, an, regions)
    plate = (regions["nail"] > 0.999) & r.mask
    skin = (regions["dorsum"] > 0.9) & (regions["nail"] < 0.01) & r.mask
    assert plate.sum() > 50
    # (the fine wrinkles and the nail's own ridges fade out at RES², unaliased)
    for name in ("pores", "knuckle_dip"):
        on_skin = np.abs(layers[name][skin]).max()
        assert on_skin > 1e-4, name  # they are on the skin
        assert np.abs(layers[name][plate]).max() < 0.01 * on_skin, name  # not on the plate


def _luminance(srgb, mask):
    from nimble_addon.build.appearance import spectral as sp

    return float(sp.luminance(sp.srgb_decode(np.asarray(srgb, np.float64)[mask])).mean())


def test_free_edge_is_lighter_than_the_skin_and_greyer_on_dark_skin(geometry,
                                                                    darkest_and_lightest):
    r, an, regions, masks = geometry
    free = (regions["free_edge"] > 0.8) & r.mask
    y = {k: (_luminance(m["diffuse"], free), _luminance(m["diffuse"], masks["nail_skin"]))
         for k, m in darkest_and_lightest.items()}
    for kind, (y_free, y_skin) in y.items():
        assert y_free > y_skin, kind
        spec = darkest_and_lightest[kind]["spec"][..., 0]
        core = masks["nail"]
        assert spec[core].std() < 0.02, kind  # the plate's gloss carries no pore pattern
    assert y["dark"][0] < 0.8 * y["light"][0]  # ivory-grey keratin, not paper white


def test_each_type_of_the_population_falls_in_its_ita_class(geometry):
    """The population's hands, classified like the dataset benchmark (ITA° of the median
    colour over the skin's vertices), land in their own Fitzpatrick class or next to it,
    most in their own."""
    from nimble_addon import hair

    r, an, regions, masks = geometry
    model = load_model()
    u, v = np.asarray(model.skin_uv).T
    rows = np.clip(np.round((1 - v) * (RES - 1)).astype(int), 0, RES - 1)
    cols = np.clip(np.round(u * (RES - 1)).astype(int), 0, RES - 1)
    people = pop.sample_population(42, 0)
    ctx = pop.build_context(r, an, regions, 0)
    own = 0
    for ind in people:
        d = pop.hand_maps(ctx, ind)["diffuse"][rows, cols].astype(np.float64)
        lab = hair._srgb_to_lab(np.median(d, axis=0))
        ita = np.degrees(np.arctan2(lab[0] - 50.0, lab[2]))
        t = next((c for bound, c in hair.ITA_CLASSES if ita > bound), 6)
        assert abs(t - ind["fitzpatrick"]) <= 1, (ind["fitzpatrick"], ita)
        own += t == ind["fitzpatrick"]
    assert own >= 0.8 * len(people)


def test_default_alpha_sampling_meets_every_type(geometry):
    """α as the dataset draws it (the default job) meets every Fitzpatrick class in a
    share not far from the population's one in six."""
    from nimble_addon import hair
    from nimble_addon.dataset import jobs, sampling

    model = load_model()
    job = jobs.parse_job({"samples": 300, "seed": 0})
    types = [hair.skin_type(model, sampling.draw_sample(job, i, ["studio"])["alpha"])
             for i in range(300)]
    share = np.bincount(types, minlength=7)[1:] / len(types)
    assert share.min() >= 0.06 and share.max() <= 0.35, share
