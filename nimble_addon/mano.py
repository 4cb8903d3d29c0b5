"""The skin in MANO's 778-vertex topology, from the authors' ``NIMBLE_MANO_VREG.pkl``.

That file registers every MANO vertex on the NIMBLE skin surface: ``lmk_faces_idx`` picks a
skin face and ``lmk_bary_coords`` the barycentric weights inside it, for one registration
((778,) and (778, 3)) or several ((R, 778) and (R, 778, 3)), in which case the MANO vertex is
the mean of the R registrations (as the authors' code does). ``load_model`` keeps the file's
content (read through the restricted unpickler) when it sits in the model folder; the packaged
model has none.
"""

import numpy as np

MANO_VREG_FILE = "NIMBLE_MANO_VREG.pkl"
N_MANO_VERTICES = 778


class ManoUnavailableError(RuntimeError):
    """The model has no MANO registration (no NIMBLE_MANO_VREG.pkl next to it)."""


def mano_registration(model):
    """(faces (R, 778, 3) skin-vertex indices, weights (R, 778, 3)) for the model, validated
    once and cached on it. Raises ManoUnavailableError or ValueError (naming the problem)."""
    cached = model.__dict__.get("_mano_registration")
    if cached is not None:
        return cached
    raw = (model.official_extras or {}).get("__mano_vreg__")
    if raw is None:
        raise ManoUnavailableError(
            f"this model has no MANO registration: put the authors' {MANO_VREG_FILE} in the "
            "model folder to get the skin in MANO's topology")
    if not isinstance(raw, dict) or not {"lmk_faces_idx", "lmk_bary_coords"} <= set(raw):
        got = sorted(raw) if isinstance(raw, dict) else type(raw).__name__
        raise ValueError(f"{MANO_VREG_FILE}: expected the keys 'lmk_faces_idx' and "
                         f"'lmk_bary_coords', got {got}")
    fidx = np.asarray(raw["lmk_faces_idx"])
    bary = np.asarray(raw["lmk_bary_coords"], dtype=np.float64)
    if fidx.ndim == 1:
        fidx, bary = fidx[None], bary[None]
    n_faces = model.skin_f.shape[0]
    if (fidx.ndim != 2 or fidx.shape[1] != N_MANO_VERTICES
            or bary.shape != fidx.shape + (3,)):
        raise ValueError(f"{MANO_VREG_FILE}: expected lmk_faces_idx (R, 778) and "
                         f"lmk_bary_coords (R, 778, 3), got {fidx.shape} and {bary.shape}")
    if not np.issubdtype(fidx.dtype, np.integer) or fidx.min() < 0 or fidx.max() >= n_faces:
        raise ValueError(f"{MANO_VREG_FILE}: lmk_faces_idx must be skin face indices in "
                         f"[0, {n_faces})")
    if not np.all(np.isfinite(bary)) or np.abs(bary.sum(-1) - 1.0).max() > 1e-3:
        raise ValueError(f"{MANO_VREG_FILE}: lmk_bary_coords must be finite barycentric "
                         "weights summing to 1")
    reg = (model.skin_f[fidx], bary)
    model.__dict__["_mano_registration"] = reg
    return reg


def has_mano(model):
    try:
        mano_registration(model)
    except ManoUnavailableError:
        return False
    return True


def skin_to_mano(model, skin_v):
    """Posed skins (B, NS, 3) -> MANO-topology vertices (B, 778, 3)."""
    faces, weights = mano_registration(model)
    corners = np.asarray(skin_v)[:, faces]  # (B, R, 778, 3 corners, 3)
    return np.einsum("brvcx,rvc->bvx", corners, weights) / faces.shape[0]
