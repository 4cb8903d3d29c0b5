"""Run MediaPipe Hands (trained on real photographs) on images; print one JSON line per image.

Runs inside the detector venv (``scripts/setup_detector_venv.sh``), not the project's venv:

    .venv-detector/bin/python benchmarks/realism/detect.py IMAGE...

Each line: ``{"image": path, "hands": [{"score", "handedness", "landmarks": [[x, y] px] * 21}]}``
(MediaPipe's 21-landmark order: wrist, thumb CMC/MCP/IP/tip, then each finger MCP/PIP/DIP/tip).
"""

import json
import os
import sys

os.environ.setdefault("GLOG_minloglevel", "2")


def main(paths):
    import cv2
    from mediapipe.python.solutions import hands

    with hands.Hands(static_image_mode=True, max_num_hands=4, model_complexity=1,
                     min_detection_confidence=0.5) as detector:
        for path in paths:
            bgr = cv2.imread(path, cv2.IMREAD_COLOR)
            if bgr is None:
                print(json.dumps({"image": path, "error": "unreadable"}), flush=True)
                continue
            h, w = bgr.shape[:2]
            result = detector.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            found = []
            for lms, hand in zip(result.multi_hand_landmarks or [],
                                 result.multi_handedness or []):
                found.append({
                    "score": float(hand.classification[0].score),
                    "handedness": hand.classification[0].label,
                    "landmarks": [[lm.x * w, lm.y * h] for lm in lms.landmark],
                })
            print(json.dumps({"image": path, "hands": found}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
