"""The appearance model: the spectral skin model, the PCA maths, the tangent-space
convention, and -- when the packaged model has textures -- the shipped texture spaces.

Core tests, no bpy. The packaged-model checks skip (with the reason) until
``python -m nimble_addon.build`` has written textures into ``nimble_addon/data/nimble_model.npz``.
"""

import numpy as np
import pytest

from nimble_addon.build.appearance import pca, population, raster, relief
from nimble_addon.build.appearance import spectral as sp
from nimble_addon.build.appearance.builder import luminance_span, sample_texels
from nimble_addon.build.appearance.mesh_inputs import SkinMesh
from nimble_addon.model import TextureSpace, normalize_normal_map, upsample_bilinear

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


# ------------------------------------------------------------------ spectral model
def _lab(rgb_linear):
    import colour

    xyz = colour.RGB_to_XYZ(rgb_linear, colour.RGB_COLOURSPACES["sRGB"],
                            illuminant=colour.RGB_COLOURSPACES["sRGB"].whitepoint)
    return colour.XYZ_to_Lab(
        xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    )


def test_white_normalisation_and_reflectance_range():
    w = sp.xyz_weights()
    assert w.shape == (len(sp.WAVELENGTHS), 3)
    np.testing.assert_allclose(w.sum(0)[1], 1.0, atol=1e-9)  # a perfect reflector has Y = 1
    np.testing.assert_allclose(sp.spectra_to_linear_srgb(np.ones(len(sp.WAVELENGTHS))),
                               [1, 1, 1], atol=5e-3)  # ... and is D65 white (10-nm sampling)
    r = sp.reflectance(sp.SkinParams(melanin=np.geomspace(0.002, 0.8, 20)[:, None],
                                     blood=np.geomspace(0.001, 0.2, 10)[None]))
    assert np.all(np.isfinite(r)) and r.min() > 0 and r.max() < 1


def test_more_melanin_is_darker_monotonically():
    mel = np.geomspace(0.005, 0.6, 25)
    y = sp.luminance(sp.skin_rgb(sp.SkinParams(melanin=mel)))
    assert np.all(np.diff(y) < 0)
    assert y[0] / y[-1] > 5  # fair to very dark skin spans a wide luminance range
    # and in every channel
    rgb = sp.skin_rgb(sp.SkinParams(melanin=mel))
    assert np.all(np.diff(rgb, axis=0) < 0)


def test_haemoglobin_makes_skin_redder_and_darker():
    blood = np.geomspace(0.002, 0.15, 12)
    rgb = sp.skin_rgb(sp.SkinParams(melanin=0.03, blood=blood))
    lab = _lab(rgb)
    assert np.all(np.diff(lab[:, 1]) > 0)  # a* (redness) rises with blood
    assert np.all(np.diff(rgb[:, 0] / rgb[:, 1]) > 0)  # R/G rises
    assert np.all(np.diff(sp.luminance(rgb)) < 0)


def test_deoxygenated_blood_and_veins_are_bluer():
    oxy = sp.skin_rgb(sp.SkinParams(blood=0.05, oxygenation=0.95))
    deoxy = sp.skin_rgb(sp.SkinParams(blood=0.05, oxygenation=0.2))
    assert deoxy[0] < oxy[0]  # deoxy-Hb absorbs more red
    skin = sp.skin_rgb(sp.SkinParams(melanin=0.03))
    vein = sp.skin_rgb(sp.SkinParams(melanin=0.03, vein_mm=0.6))
    assert vein[0] < skin[0] and (skin[0] - vein[0]) > 3 * abs(skin[2] - vein[2])


def test_absorption_tables_match_their_sources():
    # spot values of Prahl's table and the melanin power law
    lam = sp.WAVELENGTHS
    assert sp.EPS_HBO2[list(lam).index(540)] == 53236 and sp.EPS_HB[list(lam).index(560)] == 53788
    np.testing.assert_allclose(sp.mua_eumelanin(np.array([500.0])), 6.6e11 * 500 ** -3.33)
    assert np.all(np.diff(sp.mua_eumelanin()) < 0) and np.all(np.diff(sp.mua_pheomelanin()) < 0)


def test_srgb_round_trip():
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(sp.srgb_decode(sp.srgb_encode(x)), x, atol=1e-9)


# ------------------------------------------------------------------ population
def test_population_design():
    people = population.sample_population(42, seed=0)
    assert len(people) >= 38
    assert {p["fitzpatrick"] for p in people} == set(range(1, 7))
    assert {p["sex"] for p in people} == {"F", "M"}
    ages = [p["age"] for p in people]
    assert min(ages) < 30 and max(ages) > 70
    mel = {t: np.mean([p["melanin"] for p in people if p["fitzpatrick"] == t]) for t in range(1, 7)}
    assert all(mel[t] < mel[t + 1] for t in range(1, 6))
    assert population.sample_population(42, seed=0) == people  # deterministic


# ------------------------------------------------------------------ PCA with low-res components
def test_projector_is_the_least_squares_projection_for_bilinear_upsampling():
    rng = np.random.default_rng(0)
    proj = pca.Projector((24, 20), (6, 5))
    low = rng.normal(size=(6, 5, 3))
    full = upsample_bilinear(low, 24, 20)
    z = proj.z(full)
    np.testing.assert_allclose(proj.basis_from_z(z), low, atol=1e-4)  # exact on range(U)
    # basis_from_z of a unit z upsamples to a unit-norm full-resolution image
    zu = rng.normal(size=(6, 5, 3))
    zu /= np.linalg.norm(zu)
    np.testing.assert_allclose(np.linalg.norm(upsample_bilinear(proj.basis_from_z(zu), 24, 20)), 1,
                               atol=1e-5)
    # the residual of a generic image is orthogonal to range(U)
    x = rng.normal(size=(24, 20, 3))
    res = x - upsample_bilinear(proj.basis_from_z(proj.z(x)), 24, 20)
    assert abs(np.sum(res * full)) < 1e-3 * np.linalg.norm(res) * np.linalg.norm(full)


def test_loo_rmse_matches_brute_force():
    rng = np.random.default_rng(1)
    H, W, h, w, n, k = 16, 12, 4, 3, 7, 4
    proj = pca.Projector((H, W), (h, w))
    xs = rng.normal(size=(n, H, W, 3)) * 0.1 + upsample_bilinear(
        rng.normal(size=(n, h, w, 3)), H, W
    )
    mean = xs.mean(0)
    zs = np.stack([proj.z(x) for x in xs])
    sq = np.array([((x - mean) ** 2).sum() for x in xs])
    fast = pca.loo_rmse(zs, sq, H * W * 3, kmax=k)
    for i in range(n):
        others = np.delete(xs, i, 0)
        m = others.mean(0)
        zo = np.stack([proj.z(x - m) for x in others]).reshape(n - 1, -1)
        _, _, vt = np.linalg.svd(zo, full_matrices=False)
        r = xs[i] - m
        zr = proj.z(r).reshape(-1)
        for kk in range(k + 1):
            a = vt[:kk] @ zr
            rec = upsample_bilinear(proj.basis_from_z((vt[:kk].T @ a).reshape(h, w, 3)), H, W)
            brute = np.sqrt(((r - rec) ** 2).mean())
            np.testing.assert_allclose(fast[i, kk], brute, rtol=1e-4)


def test_sample_texels_matches_evaluate():
    rng = np.random.default_rng(2)
    space = TextureSpace(mean=rng.uniform(0.3, 0.7, (32, 32, 3)).astype(np.float32),
                         basis=rng.normal(size=(10, 8, 8, 3)).astype(np.float32) * 0.01,
                         std=np.linspace(3, 0.5, 10))
    alpha = rng.standard_normal((3, 10))
    full = space.evaluate(alpha)
    rr, cc = rng.integers(0, 32, 50), rng.integers(0, 32, 50)
    np.testing.assert_allclose(sample_texels(space, rr, cc, alpha), full[:, rr, cc], atol=1e-5)


# ------------------------------------------------------------------ tangent-space normals
def _quad_mesh(flip_v=False):
    # a 40 x 40 mm square in the z = 0 plane facing +z; u along +x, v along +y (or -y)
    verts = np.array([[0, 0, 0], [40, 0, 0], [40, 40, 0], [0, 40, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = verts[:, :2] / 40 * 0.8 + 0.1
    if flip_v:
        uv[:, 1] = 1 - uv[:, 1]  # mirrored UVs: the bitangent sign flips
    joints = np.zeros((25, 3))
    return SkinMesh(verts, faces, uv, faces.copy(), joints)


@pytest.mark.parametrize("flip_v", [False, True])
def test_height_ramps_give_the_expected_tangent_space_normals(flip_v):
    mesh = _quad_mesh(flip_v)
    r = raster.rasterize(mesh, 64)
    inner = np.zeros_like(r.mask)
    inner[12:52, 12:52] = True
    assert r.mask[inner].all()
    def same(a, b):
        np.testing.assert_allclose(a, np.broadcast_to(np.asarray(b, float), a.shape), atol=1e-9)

    same(r.normal[inner], [0, 0, 1])
    same(r.tangent[inner], [1, 0, 0])  # T along dP/du
    same(r.bitangent[inner], [0, -1 if flip_v else 1, 0])  # B along dP/dv
    slope = 0.2
    for axis, expect in ((0, (-slope, 0)), (1, (0, -slope * (-1 if flip_v else 1)))):
        h = slope * r.pos[..., axis]  # a ramp rising along +x (or +y) in mm per mm
        n = relief.normal_map(relief.tangent_gradients(r, h)) * 2 - 1
        want = np.array([expect[0], expect[1], 1.0])
        want /= np.linalg.norm(want)
        np.testing.assert_allclose(n[inner], np.broadcast_to(want, n[inner].shape), atol=1e-6)


def test_chart_mask_matches_rasterize():
    mesh = _quad_mesh()
    np.testing.assert_array_equal(
        raster.chart_mask(mesh.uv, mesh.uv_f, 50), raster.rasterize(mesh, 50).mask
    )


# ------------------------------------------------------------------ the shipped texture spaces
def _dev_textures(path):
    """NIMBLE_APPEARANCE_TEXTURES=<textures.npz> (written by ``python -m
    nimble_addon.build.appearance``): check a build before it is assembled into the model."""
    import types

    from nimble_addon.build.appearance.mesh_inputs import load_skin_mesh

    with np.load(path) as z:
        spaces = {m: TextureSpace(mean=z[f"tex_{m}_mean"].astype(np.float32),
                                  basis=z[f"tex_{m}_basis"].astype(np.float32),
                                  std=z[f"tex_{m}_std"].astype(np.float64))
                  for m in ("diffuse", "normal", "spec")}
    mesh = load_skin_mesh()

    def textures(alpha=None):
        a = np.zeros((1, 10)) if alpha is None else np.atleast_2d(alpha)
        return {m: s.evaluate(a) for m, s in spaces.items()}

    return types.SimpleNamespace(textures_space=spaces, has_textures=True, skin_uv=mesh.uv,
                                 skin_uv_f=mesh.uv_f, textures=textures)


@pytest.fixture(scope="module")
def packaged():
    import os

    from nimble_addon.loading import PACKAGED_MODEL_PATH
    from nimble_addon.formats.packaged import load_packaged

    if os.environ.get("NIMBLE_APPEARANCE_TEXTURES"):
        return _dev_textures(os.environ["NIMBLE_APPEARANCE_TEXTURES"])
    if not PACKAGED_MODEL_PATH.is_file():
        pytest.skip(f"the packaged model is not built yet ({PACKAGED_MODEL_PATH}); "
                    "run `python -m nimble_addon.build`")
    model = load_packaged(PACKAGED_MODEL_PATH)
    if not model.has_textures:
        pytest.skip("the packaged model has no textures yet (built with --no-textures or "
                    "before the appearance model existed)")
    if model.skin_uv is None:
        pytest.skip("the packaged model has no skin UVs, so the skin region is unknown")
    return model


@pytest.fixture(scope="module")
def skin_mask(packaged):
    h, w = packaged.textures_space["diffuse"].size
    low = raster.chart_mask(packaged.skin_uv, packaged.skin_uv_f, 256)
    from scipy import ndimage

    low = ndimage.binary_erosion(low, iterations=1)  # stay clear of the chart borders
    return np.repeat(np.repeat(low, h // 256, 0), w // 256, 1)


def test_mean_maps_are_at_least_1024(packaged):
    for name, space in packaged.textures_space.items():
        assert min(space.size) >= 1024, name
        assert space.basis.shape[0] >= 10 and space.std.shape[0] >= 10
        assert space.mean.shape[-1] == 3


def test_luminance_spans_light_to_dark_skin(packaged, skin_mask):
    lum, p5, p95, ratio = luminance_span(packaged.textures_space["diffuse"], skin_mask, n_draws=100)
    assert ratio >= 2.5, (p5, p95)


def test_values_finite_in_range_and_normals_unit(packaged, skin_mask):
    rng = np.random.default_rng(3)
    alpha = np.vstack(
        [np.zeros(10), rng.standard_normal((2, 10)), 2.5 * rng.standard_normal((1, 10))]
    )
    rr, cc = np.nonzero(skin_mask)
    pick = rng.choice(len(rr), 50000, replace=False)
    for name, space in packaged.textures_space.items():
        assert np.all(np.isfinite(space.mean)) and np.all(np.isfinite(space.basis))
        out = space.evaluate(alpha[:1])  # full resolution once
        assert np.all(np.isfinite(out)) and out.min() >= 0 and out.max() <= 1
        vals = sample_texels(space, rr[pick], cc[pick], alpha)
        assert np.all(np.isfinite(vals)) and vals.min() >= 0 and vals.max() <= 1
        if name == "normal":
            # α ~ N(0, 1) (rows 0-2): the plain PCA keeps unit length within 5 % on all but
            # a few texels (steep nail rims, deep creases), within 15 % everywhere; z > 0
            n = vals[:3] * 2 - 1
            length = np.linalg.norm(n, axis=-1)
            assert np.mean(np.abs(length - 1) < 0.05) > 0.999, (length.min(), length.max())
            assert np.all(np.abs(length - 1) < 0.15), (length.min(), length.max())
            assert np.all(n[..., 2] > 0)
            # far out (row 3, 2.5 σ) it drifts; textures(normalize_normals=True) fixes that
            n = normalize_normal_map(vals[3:]) * 2 - 1
            np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
            assert np.all(n[..., 2] > 0)


def test_normal_map_renormalization():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(500, 3)) * [0.3, 0.3, 1.0]
    n[:5, 2] = -0.2  # PCA far from the mean can even tip a normal below the surface
    enc = np.clip(0.5 + 0.5 * n, 0, 1)
    out = normalize_normal_map(enc) * 2 - 1
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-5)
    assert out[:, 2].min() > 0
    unit = n / np.linalg.norm(n, axis=-1, keepdims=True)
    unit = unit[unit[:, 2] > 0.05]
    np.testing.assert_allclose(normalize_normal_map(0.5 + 0.5 * unit) * 2 - 1, unit, atol=1e-5)


def test_textures_change_with_alpha(packaged, skin_mask):
    rr, cc = np.nonzero(skin_mask)
    pick = np.random.default_rng(5).choice(len(rr), min(len(rr), 200000), replace=False)
    rr, cc = rr[pick], cc[pick]  # 200 000 skin texels: every component moves some of them
    for name, space in packaged.textures_space.items():
        base = sample_texels(space, rr, cc, np.zeros((1, 10)))
        for k in range(10):
            a = np.zeros((1, 10))
            a[0, k] = 1.0
            diff = np.abs(sample_texels(space, rr, cc, a) - base).max()
            assert diff > 1e-3, (name, k, diff)
    t = packaged.textures(np.ones(10) * 0.5)
    t0 = packaged.textures()
    assert all(np.abs(t[m] - t0[m]).max() > 1e-3 for m in t)


# ------------------------------------------------------------------ anatomy on the source hand
def test_regions_on_the_source_hand():
    from nimble_addon.build.appearance import anatomy
    from nimble_addon.build.appearance.mesh_inputs import CACHE, GLB_TGZ, from_glb

    if not (CACHE / GLB_TGZ).is_file():
        pytest.skip(f"{CACHE / GLB_TGZ} not fetched (npm pack @webxr-input-profiles/assets@1.0.20)")
    mesh = from_glb()
    assert mesh.joints.shape == (25, 3) and mesh.faces.max() < len(mesh.verts)
    r = raster.rasterize(mesh, 192)
    an = anatomy.attach_positions(anatomy.classify(r, mesh), r)
    reg = anatomy.region_masks(an)
    m = r.mask
    # the palm side faces the palm normal; the thumb tip sits on the palm side of the hand
    assert (
        (an.q[..., 2][m][reg["palm"][m] > 0.9]).mean()
        > (an.q[..., 2][m][reg["dorsum"][m] > 0.9]).mean()
    )
    assert an.frame.coords(mesh.joints[4])[2] > 0
    # palm and dorsum each cover a good share of the skin; nails are small and dorsal
    assert 0.25 < reg["palm"][m].mean() < 0.75
    nail = reg["nail"][m] > 0.5
    assert 0.002 < nail.mean() < 0.05
    assert np.all(reg["palm"][m][nail] < 0.5)
    assert np.all(np.isin(an.bone[m][nail], anatomy.DISTAL_BONES))
