"""The "dataset21" keypoints on hands the fit never saw: distance of the joint keypoints to
the NIMBLE joint centres, of the wrist to the crease-section centre, of the tips to the
NIMBLE fingertip joints; and the time to fit the regressor (what a model without a shipped
regressor pays once). ``.venv/bin/python benchmarks/bench_keypoints.py [N]``"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import nimble_addon
from nimble_addon import keypoints as kp


def main(n=64):
    model = nimble_addon.load_model()
    rng = np.random.default_rng(99)
    out = model.forward(theta=np.clip(rng.standard_normal((n, 30)), -2, 2),
                        beta=np.clip(rng.standard_normal((n, 20)), -2, 2),
                        root_rotation=rng.standard_normal((n, 3)))
    k = model.keypoints(out.skin_v)
    j = nimble_addon.keypoints21(out.joints)
    e = np.linalg.norm(k - j, axis=-1)
    je = e[:, kp.JOINT_KEYPOINTS]
    wrist = np.array([np.linalg.norm(k[i, 0] - kp.crease_centre(out.skin_v[i], model.skin_f,
                                                                 out.joints[i]))
                      for i in range(n)])
    print(f"{n} unseen hands (prior theta, beta, random root)")
    print(f"joint keypoints vs NIMBLE joints: mean {je.mean():.2f} mm, max {je.max():.2f} mm")
    print(f"wrist vs crease-section centre:   mean {wrist.mean():.2f} mm, max {wrist.max():.2f} mm")
    print(f"wrist vs NIMBLE wrist joint:      mean {e[:, 0].mean():.2f} mm")
    print(f"tips vs NIMBLE fingertip joints:  mean {e[:, kp.TIP_KEYPOINTS].mean():.2f} mm")
    times = []
    for _ in range(3):
        t = time.perf_counter()
        kp.fit_dataset21(model)
        times.append(time.perf_counter() - t)
    print(f"fit of the regressor: {min(times):.2f} s (best of 3); shipped file "
          f"{kp.PACKAGED_REGRESSOR_PATH.stat().st_size} bytes")


if __name__ == "__main__":
    main(*map(int, sys.argv[1:]))
