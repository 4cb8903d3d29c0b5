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
