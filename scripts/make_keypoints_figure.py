"""Figure of the 21-keypoint conventions on the packaged model's template (dev tool):
``.venv/bin/python scripts/make_keypoints_figure.py [OUT]`` -> docs/images/keypoints_dataset21.png
by default. Needs matplotlib (requirements-build.txt)."""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(out=ROOT / "docs" / "images" / "keypoints_dataset21.png"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import nimble_addon
    from nimble_addon import keypoints as kp
    from nimble_addon.convert import SKELETON21

    model = nimble_addon.load_model()
    o = model.forward(pose_aa=np.zeros((20, 3)))
    skin, joints = o.skin_v[0], o.joints[0]
    surf = np.unique(model.skin_f)
    new = model.keypoints(o.skin_v)[0]
    old = nimble_addon.keypoints21(joints)
    origin, normal = kp.crease_plane(joints)
    ring, _, _ = kp.plane_section(skin, model.skin_f, origin, normal)
    ring = ring.reshape(-1, 3)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), dpi=110)
    for ax, (a, b), title in ((axes[0], (0, 2), "from the palm (x along the fingers, -z towards "
                                                 "the thumb)"),
                              (axes[1], (0, 1), "from the thumb side (+y dorsal)")):
        ax.scatter(skin[surf, a], skin[surf, b], s=0.3, c="0.8", rasterized=True)
        ax.scatter(ring[:, a], ring[:, b], s=2, c="tab:blue", label="skin section at the "
                                                                     "distal wrist crease")
        for i, j in SKELETON21:
            ax.plot(new[[i, j], a], new[[i, j], b], c="tab:red", lw=1)
        ax.scatter(new[:, a], new[:, b], s=14, c="tab:red", zorder=3,
                   label='"dataset21" (wrist, joint centres, tips on the skin)')
        ax.scatter(old[:, a], old[:, b], s=22, marker="x", c="k", zorder=4,
                   label='"nimble_joints21" (the NIMBLE joints)')
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("mm", fontsize=7)
    axes[0].invert_yaxis()
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, markerscale=2,
               frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(out, dpi=110)
    print(out, Path(out).stat().st_size, "bytes")


if __name__ == "__main__":
    main(*sys.argv[1:])
