#!/usr/bin/env python3
"""Mirror a real recording folder left-right, for a second look at the same data.

  mirror_recording.py SRC DST

SRC is a folder as `phd_eval --real` reads it (camera.json, keypoints_body25b/ with OpenPose
BODY_25B files, truth_markers_camera.json, optional calibration*.json). DST gets the same
files mirrored: image x -> width - x (detections with confidence 0 stay as they are), the
principal point likewise, the left and right keypoints swapped, the pseudo-truth's camera x
negated and its L/R point names swapped. That is a valid recording of a mirrored person, so
a fit that were exactly left-right symmetric would score the same on both
(docs/RESULTS.md, "How stable these figures are"). Frames (images) are not copied.
Standard library only.
"""
import json
import os
import sys

# BODY_25B: 0-16 in COCO-17 order, 17 neck, 18 head top, 19-21 left big toe, small toe,
# heel, 22-24 the right ones.
BODY25B_PAIRS = [(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16), (19, 22), (20, 23), (21, 24)]


def swapped_name(name):
    if name[:1] == "R":
        return "L" + name[1:]
    if name[:1] == "L":
        return "R" + name[1:]
    return name


def mirror_keypoints(src, dst, width):
    with open(src) as f:
        doc = json.load(f)
    perm = list(range(25))
    for a, b in BODY25B_PAIRS:
        perm[a], perm[b] = b, a
    for person in doc.get("people", []):
        flat = person.get("pose_keypoints_2d")
        if not flat:
            continue
        if len(flat) != 75:
            sys.exit(f"{src}: {len(flat)} numbers per person, expected BODY_25B's 75")
        pts = [flat[3 * i:3 * i + 3] for i in range(25)]
        pts = [[width - x if c > 0 else x, y, c] for x, y, c in pts]
        person["pose_keypoints_2d"] = [v for i in range(25) for v in pts[perm[i]]]
    with open(dst, "w") as f:
        json.dump(doc, f)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    src, dst = sys.argv[1], sys.argv[2]
    with open(os.path.join(src, "camera.json")) as f:
        cam = json.load(f)
    width = cam["width"]
    cam["cx"] = width - cam["cx"]
    os.makedirs(os.path.join(dst, "keypoints_body25b"), exist_ok=True)
    with open(os.path.join(dst, "camera.json"), "w") as f:
        json.dump(cam, f, indent=2)
    kp = os.path.join(src, "keypoints_body25b")
    for name in sorted(os.listdir(kp)):
        mirror_keypoints(os.path.join(kp, name), os.path.join(dst, "keypoints_body25b", name), width)
    for name in os.listdir(src):
        if name.startswith("calibration") and name.endswith(".json"):
            mirror_keypoints(os.path.join(src, name), os.path.join(dst, name), width)
    with open(os.path.join(src, "truth_markers_camera.json")) as f:
        truth = json.load(f)

    def frame(points):
        return {swapped_name(n): [-v[0], v[1], v[2]] for n, v in points.items()}

    truth["frames"] = [frame(fr) for fr in truth["frames"]]
    if isinstance(truth.get("static_frame0"), dict):
        truth["static_frame0"] = frame(truth["static_frame0"])
    with open(os.path.join(dst, "truth_markers_camera.json"), "w") as f:
        json.dump(truth, f)


if __name__ == "__main__":
    main()
