#!/usr/bin/env python3
"""Make a variant of a real recording folder that stands for another kind of video.

  make_variant.py SRC DST [options]

SRC is a folder as `phd_eval --real` reads it (camera.json, keypoints_body25b/ with OpenPose
BODY_25B files, truth_markers_camera.json, optional calibration*.json); DST gets the same
files changed as the options say, applied in this order, so that DST is again a valid
`phd_eval --real` folder (frame i of the keypoints is frame i of the pseudo-truth). The
subject is, in each frame, the person nearest the pseudo-truth's projection; only the
subject's points are changed (other people stay as detected) unless said otherwise.

  --stride N          keep every N-th frame (a video at 1/N the frame rate), renumbered
                      0, 1, 2, ... (the truth likewise)
  --keep-numbers      with --stride: the files keep their numbers (0, 2, 4, ...: frames
                      extracted with a step, named by their place in the video)
  --scale S           the image scaled by S (a lower-resolution video): points and camera
  --upper             the hips and everything below dropped (a desk / webcam video)
  --crop-bottom F     the image cut at row F x height: points below it dropped, the
                      camera's height made the row (the legs partly out of the frame)
  --conf-scale C      confidences times C (a weaker detector)
  --jitter PX         Gaussian noise of PX pixels (standard deviation) on each point
  --drop P            each point dropped with probability P
  --swap P            with probability P per frame, one random left/right limb pair (arms:
                      wrist + elbow, legs: ankle + knee + feet) swapped
  --out-of-view A:B   frames A..B (after --stride) without the subject (everyone else kept),
                      and K frames (--border-frames) either side with only part of the body
                      (the points past a vertical border that sweeps across it, as when
                      walking out of the image and back)
  --border-frames K   (default 4)
  --everyone          --out-of-view removes every person, not only the subject
  --alone             the other people removed (the subject alone in view)
  --no-calibration    calibration*.json not copied (no rest-pose frame)
  --seed N            random seed (default 1)

Frames (images) are not copied. Standard library only.
"""
import argparse
import json
import os
import random

# BODY_25B: 0-16 in COCO-17 order, 17 neck, 18 head top, 19-21 left big toe, small toe, heel,
# 22-24 the right ones.
TRUTH_INDEX = {"Nose": 0, "LShoulder": 5, "RShoulder": 6, "LElbow": 7, "RElbow": 8, "LWrist": 9, "RWrist": 10,
               "LHip": 11, "RHip": 12, "LKnee": 13, "RKnee": 14, "LAnkle": 15, "RAnkle": 16}
HIP_AND_BELOW = [11, 12, 13, 14, 15, 16, 19, 20, 21, 22, 23, 24]
LIMB_PAIRS = {"arm": [(7, 8), (9, 10)], "leg": [(13, 14), (15, 16), (19, 22), (20, 23), (21, 24)]}


def load(path):
    with open(path) as f:
        return json.load(f)


def save(path, doc):
    with open(path, "w") as f:
        json.dump(doc, f)


def points(person):
    flat = person.get("pose_keypoints_2d") or []
    return [flat[3 * i:3 * i + 3] for i in range(len(flat) // 3)]


def set_points(person, pts):
    person["pose_keypoints_2d"] = [v for p in pts for v in p]


def subject_index(people, truth, cam):
    """The person whose points lie nearest the truth's projection (None: no one near)."""
    best, best_d = None, float("inf")
    for i, person in enumerate(people):
        pts = points(person)
        d = []
        for name, k in TRUTH_INDEX.items():
            if name not in truth or k >= len(pts) or pts[k][2] <= 0:
                continue
            x, y, z = truth[name]
            u, v = cam["fx"] * x / z + cam["cx"], cam["fy"] * y / z + cam["cy"]
            d.append(((pts[k][0] - u) ** 2 + (pts[k][1] - v) ** 2) ** 0.5)
        if len(d) >= 4:
            d.sort()
            if d[len(d) // 2] < best_d:
                best, best_d = i, d[len(d) // 2]
    return best if best_d < 0.25 * cam["height"] else None


def drop(p):
    return [0.0, 0.0, 0.0]


class Variant:
    def __init__(self, args):
        self.a = args
        self.rng = random.Random(args.seed)

    def everyone(self, pts, row):
        """Changes that hold for every person (the image itself changed)."""
        out = []
        for x, y, c in pts:
            if c > 0 and self.a.scale != 1:
                x, y = x * self.a.scale, y * self.a.scale
            if c > 0 and row is not None and y >= row:
                x, y, c = drop(None)
            out.append([x, y, c])
        return out

    def subject(self, pts, frame, border):
        a, rng = self.a, self.rng
        if a.upper:
            for k in HIP_AND_BELOW:
                pts[k] = drop(pts[k])
        if a.swap > 0 and rng.random() < a.swap:
            for l, r in LIMB_PAIRS[rng.choice(sorted(LIMB_PAIRS))]:
                pts[l], pts[r] = pts[r], pts[l]
        out = []
        for x, y, c in pts:
            if c > 0:
                if a.jitter > 0:
                    x, y = x + rng.gauss(0, a.jitter), y + rng.gauss(0, a.jitter)
                c = min(1.0, c * a.conf_scale)
                if (a.drop > 0 and rng.random() < a.drop) or (border is not None and x > border):
                    x, y, c = drop(None)
            out.append([x, y, c])
        return out


def out_of_view_border(args, frame, pts):
    """None: the whole subject in view; -inf: none of it; else the column past which it is out."""
    if not args.out_of_view:
        return None
    a, b = (int(v) for v in args.out_of_view.split(":"))
    k = args.border_frames
    if a <= frame <= b:
        return float("-inf")
    xs = [p[0] for p in pts if p[2] > 0]
    if not xs or not (a - k <= frame <= b + k):
        return None
    t = (a - frame) / (k + 1) if frame < a else (frame - b) / (k + 1)  # 1 far from the gap, 0 at it
    return min(xs) + t * (max(xs) - min(xs))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("--keep-numbers", action="store_true")
    p.add_argument("--scale", type=float, default=1)
    p.add_argument("--upper", action="store_true")
    p.add_argument("--crop-bottom", type=float)
    p.add_argument("--conf-scale", type=float, default=1)
    p.add_argument("--jitter", type=float, default=0)
    p.add_argument("--drop", type=float, default=0)
    p.add_argument("--swap", type=float, default=0)
    p.add_argument("--out-of-view")
    p.add_argument("--border-frames", type=int, default=4)
    p.add_argument("--everyone", action="store_true")
    p.add_argument("--alone", action="store_true")
    p.add_argument("--no-calibration", action="store_true")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    v = Variant(args)

    cam = load(os.path.join(args.src, "camera.json"))
    truth = load(os.path.join(args.src, "truth_markers_camera.json"))
    new_cam = dict(cam)
    for key in ("width", "height"):
        new_cam[key] = int(round(cam[key] * args.scale))
    for key in ("fx", "fy", "cx", "cy"):
        new_cam[key] = cam[key] * args.scale
    row = None
    if args.crop_bottom is not None:
        row = args.crop_bottom * new_cam["height"]
        new_cam["height"] = int(row)
    kp_src = os.path.join(args.src, "keypoints_body25b")
    names = sorted(n for n in os.listdir(kp_src) if n.endswith(".json"))
    kept = list(range(0, len(names), args.stride))
    kp_dst = os.path.join(args.dst, "keypoints_body25b")
    os.makedirs(kp_dst, exist_ok=True)
    save(os.path.join(args.dst, "camera.json"), new_cam)
    stem = names[0].rsplit(".", 2)[0] if names[0].count(".") >= 2 else "frame"
    for new_i, old_i in enumerate(kept):
        doc = load(os.path.join(kp_src, names[old_i]))
        people = doc.get("people", [])
        s = subject_index(people, truth["frames"][old_i], cam) if old_i < len(truth["frames"]) else None
        kept_people = []
        for i, person in enumerate(people):
            if args.alone and i != s:
                continue
            pts = points(person)
            border = out_of_view_border(args, new_i, pts) if (i == s or args.everyone) else None
            if border == float("-inf"):
                continue
            if i == s:
                pts = v.subject(pts, new_i, border)
            elif border is not None:
                pts = [drop(q) if q[0] > border else q for q in pts]
            set_points(person, v.everyone(pts, row))
            kept_people.append(person)
        doc["people"] = kept_people
        save(os.path.join(kp_dst, "%s.%04d.json" % (stem, old_i if args.keep_numbers else new_i)), doc)
    if args.keep_numbers:  # frame i is still file i: the frames left out have no truth
        truth["frames"] = [fr if i in kept else {} for i, fr in enumerate(truth["frames"])]
    else:
        truth["frames"] = [truth["frames"][i] for i in kept if i < len(truth["frames"])]
    save(os.path.join(args.dst, "truth_markers_camera.json"), truth)
    if not args.no_calibration:
        for name in os.listdir(args.src):
            if name.startswith("calibration") and name.endswith(".json"):
                doc = load(os.path.join(args.src, name))
                for person in doc.get("people", []):  # the changes of the image, and --upper
                    pts = points(person)
                    if args.upper:
                        for k in HIP_AND_BELOW:
                            pts[k] = drop(pts[k])
                    set_points(person, v.everyone(pts, row))
                save(os.path.join(args.dst, name), doc)


if __name__ == "__main__":
    main()
