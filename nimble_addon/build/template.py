"""The anatomical template of the packaged NIMBLE model: skin, 20 bones, 7 muscle groups,
rest joints, joint regressor and skinning weights, and the
geometric checks of the anatomy. See docs/MODEL.md, section "Template".

    >>> from nimble_addon.build.template import load_or_build_template, template_report
    >>> tpl = load_or_build_template()        # cached in nimble_addon/data/build_cache/
    >>> report = template_report(tpl)

Everything is in model millimetres, y-up: the wrist joint at the origin, fingers along +x, the
back of the hand towards +y (palm facing -y), the thumb towards -z (a right hand).

Build-time only (numpy, scipy, gpytoolbox, tetgen, scikit-image, pygltflib); the add-on never
imports this module.
"""

import time
from pathlib import Path

import numpy as np

from ..constants import BONE_NAMES, JOINT_PARENTS, MUSCLE_GROUP_NAMES

DATA_DIR = Path(__file__).resolve().parents[1] / "data"
DEFAULT_CACHE_DIR = DATA_DIR / "build_cache"
TEMPLATE_CACHE = "template.npz"
#: Bumped whenever the template recipe changes, so stale caches are rebuilt.
TEMPLATE_VERSION = 7

TARGET_LENGTH = 185.0  # mm, wrist joint to the middle fingertip (skin)
TARGET_BREADTH = 84.0  # mm, palm breadth at the metacarpal heads (skin)

KEYS = (
    "vert", "bone_v_sep", "skin_v_sep", "bone_f", "muscle_f", "skin_f", "all_sw", "jreg_bone",
    "joints", "skin_v_surface_mask", "bone_part", "muscle_group", "muscle_tets", "skin_tets",
    "skin_uv", "skin_uv_f", "attach_vertex", "attach_bone",
)


def build_template(seed=0, cache_dir=DEFAULT_CACHE_DIR, verbose=False):
    """Build the template from the webxr source hand. Deterministic given ``seed`` (the only
    random step is the seeded search that improves poor tets). Returns a dict of numpy arrays,
    see ``KEYS``."""
    from .template_parts import bones as bm
    from .template_parts import joints as jm
    from .template_parts import muscles as mm
    from .template_parts import rig, skin

    t0 = time.time()
    log = (
        (lambda *a: print(f"[template {time.time() - t0:6.1f}s]", *a, flush=True))
        if verbose
        else (lambda *a: None)
    )
    sk = skin.build_skin(
        cache_dir, TARGET_LENGTH, TARGET_BREADTH, edge=3.0, tet_quality=(2.0, 10.0), seed=seed
    )
    n_surf = sk["n_surface"]
    SV, SF = sk["V"][:n_surf], sk["F"]
    log("skin", sk["V"].shape, SF.shape, sk["T"].shape)

    joints, dors = jm.refine_joints(
        SV, SF, sk["src_joints"], sk["src_joint_rot"], bm.head_height_fn()
    )
    bone_meshes, masks, frames = bm.build_bones(joints, dors, SV, SF)
    log("bones", sum(len(m[0]) for m in bone_meshes))

    mus = mm.build_muscles(joints, frames, bone_meshes, SV, SF, seed=seed)
    log("muscles", mus["V"].shape, mus["F"].shape, mus["T"].shape)

    # assemble bone block
    offsets = np.cumsum([0] + [len(m[0]) for m in bone_meshes])
    bone_v = np.concatenate([m[0] for m in bone_meshes])
    bone_f = np.concatenate([m[1] + o for m, o in zip(bone_meshes, offsets[:-1])])
    bone_part = np.concatenate([np.full(len(m[0]), b) for b, m in enumerate(bone_meshes)])
    jreg = rig.joint_regressor(joints, bone_meshes, masks, offsets, len(bone_v), frames)
    joints = jreg @ bone_v  # exactly what the regressor gives (equal to the design to ~1e-12)

    # soft tissue: the source's artist weights on the skin surface (diffused a little along
    # the surface, the source being low-poly), extended harmonically into
    # the skin's tet mesh, interpolated at the muscle vertices; at most 4 influences
    w_surf = rig.smooth_surface_weights(SF, sk["surface_weights"], iters=10)
    w_skin = rig.harmonic_extension(sk["V"], sk["T"], n_surf, w_surf)
    w_mus = rig.interpolate_in_tets(mus["V"], sk["V"], sk["T"], w_skin)
    sw = np.concatenate([rig.bone_weights(bone_part), rig.sparsify(w_mus), rig.sparsify(w_skin)])
    vert = np.concatenate([bone_v, mus["V"], sk["V"]])
    mask = np.zeros(len(sk["V"]), bool)
    mask[:n_surf] = True
    tpl = dict(
        vert=vert.astype(np.float64),
        bone_v_sep=np.int64(len(bone_v)),
        skin_v_sep=np.int64(len(bone_v) + len(mus["V"])),
        bone_f=bone_f.astype(np.int64),
        muscle_f=mus["F"].astype(np.int64),
        skin_f=SF.astype(np.int64),
        all_sw=sw,
        jreg_bone=jreg,
        joints=joints,
        skin_v_surface_mask=mask,
        bone_part=bone_part.astype(np.int64),
        muscle_group=mus["group"].astype(np.int64),
        muscle_tets=mus["T"].astype(np.int64),
        skin_tets=sk["T"].astype(np.int64),
        skin_uv=sk["uv"],
        skin_uv_f=sk["uv_f"].astype(np.int64),
        attach_vertex=mus["attach_vertex"].astype(np.int64),
        attach_bone=mus["attach_bone"].astype(np.int64),
        template_version=np.int64(TEMPLATE_VERSION),
        build_seconds=np.float64(time.time() - t0),
    )
    log("done")
    return tpl


def load_or_build_template(seed=0, cache_dir=DEFAULT_CACHE_DIR, rebuild=False, verbose=False):
    """The cached template (``cache_dir/template.npz``), built first if missing or stale."""
    path = Path(cache_dir) / TEMPLATE_CACHE
    if path.exists() and not rebuild:
        with np.load(path, allow_pickle=False) as z:
            tpl = {k: z[k] for k in z.files}
        if (
            int(tpl.get("template_version", -1)) == TEMPLATE_VERSION
            and int(tpl.get("seed", seed)) == seed
        ):
            for k in ("bone_v_sep", "skin_v_sep"):
                tpl[k] = int(tpl[k])
            return tpl
    tpl = build_template(seed=seed, cache_dir=cache_dir, verbose=verbose)
    tpl["seed"] = np.int64(seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **tpl)
    tmp.replace(path)
    for k in ("bone_v_sep", "skin_v_sep"):
        tpl[k] = int(tpl[k])
    return tpl


# --------------------------------------------------------------------------- measurements
def split(tpl):
    """(bone_v, muscle_v, skin_v) views of tpl['vert']."""
    v, nb, ns = tpl["vert"], int(tpl["bone_v_sep"]), int(tpl["skin_v_sep"])
    return v[:nb], v[nb:ns], v[ns:]


def hand_length(tpl, skin_v=None, joints=None):
    """Wrist joint (0) to the middle fingertip, along the middle finger: the distance from joint
    0 to the skin surface point farthest along the direction joint 0 -> middle fingertip joint."""
    sv = split(tpl)[2][tpl["skin_v_surface_mask"]] if skin_v is None else skin_v
    J = tpl["joints"] if joints is None else joints
    u = J[14] - J[0]
    u = u / np.linalg.norm(u)
    return float(((sv - J[0]) @ u).max())


def hand_breadth(tpl, skin_v=None, joints=None, slab=3.0):
    """Palm breadth at the metacarpal heads across the skin: the extent along the line from the
    index MCP (joint 6) to the little MCP (joint 21) of the skin points near the metacarpal-head
    line (within ``slab`` mm of the plane through it, and off the thumb: on the palm side of the
    index-metacarpal plane)."""
    sv = split(tpl)[2][tpl["skin_v_surface_mask"]] if skin_v is None else skin_v
    J = tpl["joints"] if joints is None else joints
    a = J[21] - J[6]
    a = a / np.linalg.norm(a)
    hand_axis = J[10] - J[0]
    hand_axis = hand_axis / np.linalg.norm(hand_axis)
    dorsal = np.cross(a, hand_axis)
    dorsal = dorsal / np.linalg.norm(dorsal)
    along = hand_axis - (hand_axis @ a) * a
    along = along / np.linalg.norm(along)
    rel = sv - J[6]
    near = np.abs(rel @ along) < slab
    # thumb exclusion: points more than 8 mm beyond the index MCP on the radial side and
    # palmar to the metacarpal plane belong to the thumb/thenar web, not the palm breadth
    depth = rel @ dorsal
    lat = rel @ a
    near &= ~((lat < -8.0) & (depth < -12.0))
    return float(lat[near].max() - lat[near].min())


def soft_tissue_thickness(tpl):
    """Skin-to-bone soft tissue (mm) along rays from the bone axis, fingers 2-5 (mean, min,
    max over the four): dorsal over the knuckles (MCP) and the PIPs, dorsal and palmar at the
    middle of the metacarpals, palmar under the middle of the distal phalanges (finger pads)
    and the fingertip pulp beyond the distal phalanges (along the finger)."""
    from .template_parts import geom
    from ..constants import BONE_NAMES

    bone_v, _, skin_v = split(tpl)
    sv = skin_v[tpl["skin_v_surface_mask"]]
    SF = tpl["skin_f"]
    J = tpl["joints"]
    bp = tpl["bone_part"]
    part_f = bp[tpl["bone_f"][:, 0]]
    up = np.array([0.0, 1.0, 0.0])

    def tissue(origin, u, bone):
        t_skin = geom.ray_hits(origin[None], u[None], sv, SF)[0]
        t_bone = geom.ray_hits(origin[None], u[None], bone_v, tpl["bone_f"][part_f == bone])[0]
        return float(t_skin - t_bone)

    rows = {"knuckle_dorsal": [], "pip_dorsal": [], "metacarpal_dorsal": [], "palm_palmar": [],
            "finger_pad_palmar": [], "fingertip_pulp": []}
    for f in (5, 10, 15, 20):
        met, pro, dis = (
            BONE_NAMES.index(n)
            for n in (f"met{f // 5 + 1}", f"pro{f // 5 + 1}", f"dis{f // 5 + 1}")
        )
        rows["knuckle_dorsal"].append(tissue(J[f + 1], up, met))
        rows["pip_dorsal"].append(tissue(J[f + 2], up, pro))
        mid = 0.5 * (J[f] + J[f + 1])
        rows["metacarpal_dorsal"].append(tissue(mid, up, met))
        rows["palm_palmar"].append(tissue(mid, -up, met))
        mid_d = 0.5 * (J[f + 3] + J[f + 4])
        rows["finger_pad_palmar"].append(tissue(mid_d, -up, dis))
        u = J[f + 4] - J[f + 3]
        u = u / np.linalg.norm(u)
        rows["fingertip_pulp"].append(tissue(mid_d, u, dis))
    return {k: {"mean": round(float(np.mean(v)), 2), "min": round(float(np.min(v)), 2),
                "max": round(float(np.max(v)), 2)} for k, v in rows.items()}


def _counts(tpl, bone_v, mus_v, skin_v):
    bp, mg = tpl["bone_part"], tpl["muscle_group"]
    return {
        "bone": {"parts": int(bp.max() + 1), "vertices": len(bone_v), "faces": len(tpl["bone_f"])},
        "muscle": {
            "groups": int(mg.max() + 1),
            "vertices": len(mus_v),
            "faces": len(tpl["muscle_f"]),
            "tets": len(tpl["muscle_tets"]),
        },
        "skin": {
            "vertices": len(skin_v),
            "surface_vertices": int(tpl["skin_v_surface_mask"].sum()),
            "faces": len(tpl["skin_f"]),
            "tets": len(tpl["skin_tets"]),
        },
        "all_vertices": len(tpl["vert"]),
    }


def _part_faces(tpl):
    """([bone faces of part b] * 20, [muscle faces of group g] * 7), indexing each tissue's own
    vertices."""
    bf_part = tpl["bone_part"][tpl["bone_f"][:, 0]]
    mf_group = tpl["muscle_group"][tpl["muscle_f"][:, 0]]
    return ([tpl["bone_f"][bf_part == b] for b in range(20)],
            [tpl["muscle_f"][mf_group == g] for g in range(7)])


def _bone_parts(bone_v, bone_faces):
    """{bone name: closed, oriented, volume} per bone part."""
    from .template_parts import geom

    parts = {}
    for b, F in enumerate(bone_faces):
        closed, oriented = geom.edge_manifold_report(F)
        parts[BONE_NAMES[b]] = {"closed": closed, "oriented": oriented,
                                "volume_mm3": round(geom.signed_volume(bone_v, F), 1)}
    return parts


def _muscle_groups(tpl, mus_v, muscle_faces):
    """{group name: closed, oriented, components, volumes, vertices} per muscle group."""
    from .template_parts import geom

    mg = tpl["muscle_group"]
    mt_group = mg[tpl["muscle_tets"][:, 0]]
    groups = {}
    for g, F in enumerate(muscle_faces):
        closed, oriented = geom.edge_manifold_report(F)
        T = tpl["muscle_tets"][mt_group == g]
        groups[MUSCLE_GROUP_NAMES[g]] = {
            "closed": closed, "oriented": oriented,
            "components": int(len(np.unique(geom.components(F, len(mus_v))[np.unique(F)]))),
            "volume_mm3": round(geom.signed_volume(mus_v, F), 1),
            "tet_volume_mm3": round(float(geom.tet_volumes(mus_v, T).sum()), 1),
            "vertices": int((mg == g).sum()),
        }
    return groups


def _skin_surface(tpl, skin_v):
    from .template_parts import geom

    closed, oriented = geom.edge_manifold_report(tpl["skin_f"])
    return {
        "closed": closed,
        "oriented": oriented,
        "volume_mm3": round(geom.signed_volume(skin_v, tpl["skin_f"]), 1),
        "tet_volume_mm3": round(float(geom.tet_volumes(skin_v, tpl["skin_tets"]).sum()), 1),
        "uv_coords": len(tpl["skin_uv"]),
    }


def _tet_quality(V, T):
    """Count, inverted tets and dihedral angles of a tet mesh."""
    from .template_parts import geom

    vol = geom.tet_volumes(V, T)
    da = geom.tet_dihedral_angles(V, T)
    return {
        "count": len(T),
        "inverted": int((vol <= 0).sum()),
        "min_dihedral_deg": round(float(da.min()), 2),
        "max_dihedral_deg": round(float(da.max()), 2),
        "pct_min_dihedral_below_10deg": round(float((da.min(1) < 10).mean() * 100), 2),
    }


def _containment(tpl, bone_v, mus_v, sv, bone_faces, muscle_faces):
    """Vertices of one tissue inside another (winding numbers): bones and muscles in the skin,
    bones in muscles, muscles in other groups and in bones."""
    from .template_parts import geom

    SF, mg = tpl["skin_f"], tpl["muscle_group"]
    rep = {"inside_skin": {
        "bone_vertices_outside": int((~geom.inside(bone_v, sv, SF)).sum()),
        "muscle_vertices_outside": int((~geom.inside(mus_v, sv, SF)).sum()),
    }}
    inside_m = np.zeros(len(bone_v), bool)
    for F in muscle_faces:
        inside_m |= geom.inside(bone_v, mus_v, F)
    rep["bone_vertices_inside_muscle"] = int(inside_m.sum())
    cross = 0
    for g in range(7):
        sel = mg == g
        for h in range(7):
            if h != g:
                cross += int(geom.inside(mus_v[sel], mus_v, muscle_faces[h]).sum())
    rep["muscle_vertices_inside_other_group"] = cross
    in_bone = np.zeros(len(mus_v), bool)
    for F in bone_faces:
        in_bone |= geom.inside(mus_v, bone_v, F)
    rep["muscle_vertices_inside_bone"] = int(in_bone.sum())
    return rep


def _intersection_volumes(bone_v, mus_v, bone_faces, muscle_faces):
    """Exact solid intersections (manifold3d booleans) in mm³ per pair of parts, or None
    without manifold3d."""
    from .template_parts import geom

    try:
        bones = [geom.to_manifold(bone_v, F) for F in bone_faces]
        groups = [geom.to_manifold(mus_v, F) for F in muscle_faces]
    except ImportError:
        return None

    def table(keys, solids, others=None):
        pairs = geom.pairwise_intersection_volumes(solids, *([others] if others else []))
        return {f"{keys[0][i]}/{keys[1][j]}": round(v, 4) for (i, j), v in pairs.items()}

    return {
        "bone_bone": table((BONE_NAMES, BONE_NAMES), bones),
        "muscle_muscle": table((MUSCLE_GROUP_NAMES, MUSCLE_GROUP_NAMES), groups),
        "muscle_bone": table((MUSCLE_GROUP_NAMES, BONE_NAMES), groups, bones),
    }


def _rig_summary(tpl, bone_v):
    """Joint regressor error, skinning weight ranges, attachments, segment lengths."""
    jr = tpl["jreg_bone"] @ bone_v
    sw = tpl["all_sw"]
    return {
        "jreg_max_error_mm": float(np.abs(jr - tpl["joints"]).max()),
        "weights": {
            "min": float(sw.min()),
            "max_row_sum_error": float(np.abs(sw.sum(1) - 1).max()),
            "max_influences": int((sw > 0).sum(1).max()),
        },
        "attachments": int(len(tpl["attach_vertex"])),
        "joint_segment_lengths_mm": {
            f"{JOINT_PARENTS[j]}-{j}": round(
                float(np.linalg.norm(tpl["joints"][j] - tpl["joints"][JOINT_PARENTS[j]])), 1
            )
            for j in range(1, 25)
        },
    }


def template_report(tpl):
    """Counts, closedness/orientation per part, volumes, tet quality, hand length and breadth."""
    from .template_parts import geom

    bone_v, mus_v, skin_v = split(tpl)
    bone_faces, muscle_faces = _part_faces(tpl)
    sv = skin_v[tpl["skin_v_surface_mask"]]
    rep = {"counts": _counts(tpl, bone_v, mus_v, skin_v),
           "bones": _bone_parts(bone_v, bone_faces),
           "muscles": _muscle_groups(tpl, mus_v, muscle_faces),
           "skin": _skin_surface(tpl, skin_v),
           "muscle_tets": _tet_quality(mus_v, tpl["muscle_tets"]),
           "skin_tets": _tet_quality(skin_v, tpl["skin_tets"])}
    rep.update(_containment(tpl, bone_v, mus_v, sv, bone_faces, muscle_faces))
    rep["intersection_volume_mm3"] = _intersection_volumes(bone_v, mus_v, bone_faces,
                                                           muscle_faces)
    # tissue thickness (skin to bone), min per bone
    d = np.sqrt(geom.closest_points(bone_v, sv, tpl["skin_f"])[0])
    rep["min_bone_to_skin_mm"] = {
        BONE_NAMES[b]: round(float(d[tpl["bone_part"] == b].min()), 2) for b in range(20)
    }
    dm = np.sqrt(geom.closest_points(mus_v, sv, tpl["skin_f"])[0])
    rep["min_muscle_to_skin_mm"] = round(float(dm.min()), 2)
    rep["soft_tissue_mm"] = soft_tissue_thickness(tpl)
    rep["rest_hand_length_mm"] = round(hand_length(tpl), 2)
    rep["rest_hand_breadth_mm"] = round(hand_breadth(tpl), 2)
    rep.update(_rig_summary(tpl, bone_v))
    if "build_seconds" in tpl:
        rep["build_seconds"] = round(float(tpl["build_seconds"]), 1)
    return rep


def main(argv=None):
    import argparse
    import json

    p = argparse.ArgumentParser(
        description="Build (or load) the cached NIMBLE template and print its report."
    )
    p.add_argument("--rebuild", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    tpl = load_or_build_template(seed=args.seed, rebuild=args.rebuild, verbose=True)
    print(json.dumps(template_report(tpl), indent=1))


if __name__ == "__main__":
    main()
