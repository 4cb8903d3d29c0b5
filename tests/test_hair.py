"""Fine hair: the core's growth weights and colour (nimble_addon/hair.py), the armature's
``nimble.hair`` toggle and the batch's ``hair`` job key (rendering/hair.py)."""

import json

import numpy as np
import pytest
from render_support import run_blender, run_cli

from nimble_addon import hair
from nimble_addon.armature import merged_weights
from nimble_addon.loading import PACKAGED_MODEL_PATH, load_model
from nimble_addon.mesh import vertex_normals


@pytest.fixture(scope="module")
def packaged():
    return load_model(PACKAGED_MODEL_PATH)


def palmar_cosines(model):
    """(NS,) bone-weighted cosine between each rest skin normal and its bone's palmar
    direction (> 0: facing the palm's side)."""
    out = model.forward()
    w = merged_weights(np.asarray(model.all_sw[model.tissue_slices["skin"]], np.float64))
    n = vertex_normals(out.skin_v[0], np.asarray(model.skin_f))
    return np.einsum("nb,bk,nk->n", w, hair.palmar_directions(out.joints[0]), n), w


def test_hair_grows_on_the_back_of_the_hand_only(packaged):
    dens = hair.hair_density(packaged)
    cos_p, w = palmar_cosines(packaged)
    assert dens.shape == cos_p.shape
    assert dens.min() >= 0 and dens.max() <= 1
    assert np.all(dens[cos_p > 0.0] == 0)  # nothing on the palm's side
    distal_or_middle = w[:, [3, 6, 7, 10, 11, 14, 15, 18, 19]].sum(1) > 0.9
    assert np.all(dens[distal_or_middle] == 0)  # no hair on the nails and distal fingers
    dorsum = (w[:, [4, 8, 12, 16]].sum(1) > 0.9) & (cos_p < -0.7)
    assert dorsum.sum() > 50 and np.median(dens[dorsum]) > 0.8
    n1 = hair.hair_count(packaged, dens, per_cm2=10)
    assert 100 < n1 < 10_000
    assert hair.hair_count(packaged, dens, per_cm2=20) == pytest.approx(2 * n1, rel=0.01)


def test_skin_type_agrees_with_the_full_map_and_darkens_the_hair(packaged):
    """skin_ita evaluates only the skin vertices' texels: it matches the median of the full
    maps there; darker skin (lower ITA) gets more hair melanin."""
    alphas = [np.zeros(10), np.r_[2.0, np.zeros(9)], np.r_[-2.0, np.zeros(9)]]
    itas = []
    space = packaged.textures_space["diffuse"]
    H, W = space.size
    u, v = np.asarray(packaged.skin_uv).T
    rows = np.clip(np.round((1 - v) * (H - 1)).astype(int), 0, H - 1)
    cols = np.clip(np.round(u * (W - 1)).astype(int), 0, W - 1)
    for a in alphas:
        ita = hair.skin_ita(packaged, a)
        full = space.evaluate(a[None])[0][rows, cols].astype(np.float64)
        lab = hair._srgb_to_lab(np.median(full, axis=0))
        assert ita == pytest.approx(np.degrees(np.arctan2(lab[0] - 50, lab[2])), abs=0.5)
        itas.append(ita)
    order = np.argsort(itas)  # darkest first
    mel = [hair.hair_colour(packaged, alphas[i])[0] for i in order]
    assert mel[0] >= mel[1] >= mel[2] and mel[0] > mel[2]
    assert hair.skin_type(packaged, alphas[order[0]]) > hair.skin_type(packaged, alphas[order[2]])


TOGGLE = r"""
import numpy as np
from scipy.spatial import cKDTree
ext.register()
from nimble_hand.rig.hand import add_hand
from nimble_hand.rig.util import hand_meshes
from nimble_hand.rendering import hair as rhair
arm = add_hand(bpy.context, model_path=MODEL)
skin = hand_meshes(arm)["skin"]
r = {"default": bool(arm.nimble.hair), "before": rhair.has_hair(skin),
     "slots_before": len(skin.data.materials)}
arm.nimble.hair = True
dg = bpy.context.evaluated_depsgraph_get()
ev = skin.evaluated_get(dg)
roots = np.array([p.hair_keys[0].co for p in ev.particle_systems[0].particles])
tips = np.array([p.hair_keys[-1].co for p in ev.particle_systems[0].particles])
mesh = ev.to_mesh()
co = np.empty(len(mesh.vertices) * 3, np.float32)
mesh.vertices.foreach_get("co", co)
ev.to_mesh_clear()
d, nearest = cKDTree(co.reshape(-1, 3)).query(roots)
r.update(on=rhair.has_hair(skin), n=len(roots), nearest=nearest.tolist(),
         root_dist_mm=float(d.max() * 1000),
         length_mm=(np.linalg.norm(tips - roots, axis=1) * 1000).tolist(),
         group=rhair.HAIR_GROUP in skin.vertex_groups,
         slots_on=len(skin.data.materials))
arm.nimble.hair = False
r.update(off=rhair.has_hair(skin), group_off=rhair.HAIR_GROUP in skin.vertex_groups,
         slots_off=len(skin.data.materials),
         hair_settings=[p.name for p in bpy.data.particles])
print(json.dumps(r))
"""


def test_toggle_adds_and_removes_hair_on_the_back_of_the_hand_only(packaged):
    res, r = run_blender(f"MODEL = {str(PACKAGED_MODEL_PATH)!r}\n" + TOGGLE)
    assert res.returncode == 0 and r is not None, res.stdout[-3000:] + res.stderr[-3000:]
    assert r["default"] is False and r["before"] is False
    assert r["on"] and r["group"] and r["slots_on"] == r["slots_before"] + 1
    assert r["n"] == hair.hair_count(packaged)
    # every strand grows from the back of the hand: its nearest skin vertex is not palmar
    cos_p, _ = palmar_cosines(packaged)
    assert np.all(cos_p[np.asarray(r["nearest"])] < 0.15)
    assert r["root_dist_mm"] < 5.0
    lo, hi = hair.HAIR_LENGTH_MM
    lengths = np.asarray(r["length_mm"])
    assert 0.5 * lo < np.median(lengths) < hi and lengths.max() < 1.5 * hi
    assert not r["off"] and not r["group_off"] and r["slots_off"] == r["slots_before"]
    assert r["hair_settings"] == []


def test_batch_with_hair_renders(tmp_path):
    job = {"samples": 1, "seed": 3, "resolution": [48, 48], "cycles_samples": 2,
           "hair": True, "device": "cpu"}
    path = tmp_path / "job.json"
    path.write_text(json.dumps(job))
    out = tmp_path / "ds"
    res = run_cli("batch", "--job", path, "--out", out)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    ann = json.loads((out / "000000.json").read_text())
    assert (out / "000000.png").is_file() and ann["id"] == "000000"
    assert json.loads((out / "manifest.json").read_text())["job"]["hair"] is True
