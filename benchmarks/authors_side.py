"""The authors' side of ``compare_authors.py``: runs their torch ``NIMBLELayer`` on a folder
written by ``save_official``. Run with a Python that has torch, and their NIMBLELayer.py and
utils.py (from their repository, not part of this one) on --layer-dir; their imports of
trimesh and pytorch3d are needed only by collision, smoothing and mesh export, which this
script does not call, so stubs for them are enough.

    AUTHORS_PY benchmarks/authors_side.py --layer-dir DIR --export DIR --mode time|outputs
"""

import argparse
import json
import sys
import time

import numpy as np


def load_layer(export, layer_dir, dtype):
    sys.path.insert(0, layer_dir)
    import torch
    from NIMBLELayer import NIMBLELayer
    from utils import batch_to_tensor_device

    device = torch.device("cpu")
    # as their demo loads the files
    pm = batch_to_tensor_device(np.load(f"{export}/NIMBLE_DICT_9137.pkl", allow_pickle=True),
                                device)
    tex = batch_to_tensor_device(np.load(f"{export}/NIMBLE_TEX_DICT.pkl", allow_pickle=True),
                                 device)
    layer = NIMBLELayer(pm, tex, device, use_pose_pca=True, pose_ncomp=30, shape_ncomp=20)
    side = int(round((tex["diffuse"]["mean"].numel() / 3) ** 0.5))
    layer.tex_size = side  # their layer hard-codes 1024; the 2048² export needs this
    if dtype == "float64":
        layer = layer.double()
    return layer, torch


def geometry(layer, torch, theta, beta):
    """Their forward() minus the texture step (it always computes the maps)."""
    full_pose = layer.generate_full_pose(theta, normalized=True, with_root=False).view(-1, 20, 3)
    v_shaped, jreg_joints = layer.generate_hand_shape(beta, normalized=True)
    return layer.forward_full(v_shaped, full_pose, None, jreg_joints, layer.sw, layer.pbs)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--layer-dir", required=True)
    ap.add_argument("--export", required=True)
    ap.add_argument("--mode", choices=("time", "outputs"), default="time")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--dtype", default="float32")
    ap.add_argument("--inputs", default=None, help="npz with theta, beta, alpha (outputs mode)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--textures-only", action="store_true")
    a = ap.parse_args(argv)
    layer, torch = load_layer(a.export, a.layer_dir, a.dtype)
    torch.set_num_threads(a.threads)
    tdtype = torch.float64 if a.dtype == "float64" else torch.float32
    if a.mode == "outputs":
        z = np.load(a.inputs)
        theta, beta, alpha = (torch.tensor(z[k], dtype=tdtype) for k in ("theta", "beta", "alpha"))
        with torch.no_grad():
            skin, muscle, bone, joints, tex = layer.forward(theta, beta, alpha,
                                                            handle_collision=False)
        np.savez(a.out, skin=skin.numpy(), muscle=muscle.numpy(), bone=bone.numpy(),
                 joints=joints.numpy(), tex=tex.numpy())
        return 0
    rng = np.random.default_rng(0)
    result = {"threads": torch.get_num_threads(), "tex_size": layer.tex_size}

    def timed(fn, repeat):
        fn()
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(times))

    with torch.no_grad():
        for b in (() if a.textures_only else (1, 16, 64)):
            theta = torch.tensor(rng.random((b, 30)) * 2 - 1, dtype=tdtype)
            beta = torch.tensor(rng.random((b, 20)) * 2 - 1, dtype=tdtype)
            result[f"geometry B={b}"] = timed(lambda: geometry(layer, torch, theta, beta),
                                              a.repeat)
        alpha = torch.tensor(rng.random((1, 10)) - 0.5, dtype=tdtype)
        result[f"textures 3 maps {layer.tex_size}²"] = timed(
            lambda: layer.generate_texture(alpha), max(3, a.repeat // 3))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
