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

Other people, each a copy of the subject's points of another frame (the same body in
another pose: only size, place and motion tell it from the subject; the video is run back
and forth past its end; a point at x = 0 or y = 0, a detector's stray, is not copied),
points outside the image dropped; the copies get the image's changes (--scale,
--crop-bottom), not the subject's (--jitter, --drop, ...):
  --passer A[:N]      a passer-by crossing in front of the subject in frames A..A+N-1 (N
                      default 15): the subject as seen --passer-lag frames later, scaled by
                      --passer-scale about the horizon row cy (nearer the camera: larger,
                      its feet lower), its centre walking at a constant speed from 0.75 x
                      the image width left of the subject's to as far right; the subject's
                      points inside the passer-by's box dropped (occluded; the subject left
                      out where fewer than 3 points remain)
  --passer-scale S    (default 1.4)
  --passer-lag L      (default 50)
  --companion DX      a second person beside the subject in every frame: the subject as
                      seen --companion-lag frames later (another pose timing), its centre
                      DX px to the side of the subject's (negative: to the left), scaled by
                      --companion-scale about its centre
  --companion-lag L   (default 30)
  --companion-scale S (default 1)
  --companion-swap A:B  the companion swaps sides in frames A..B, walking behind the subject
                      (its offset eased from DX to -DX, 10 % smaller half-way, its points
                      inside the subject's box dropped)
  --first-other       the copies come first in each file (default: after the people detected)
  --stand-in A:B      frames A..B without the subject, and instead another person standing
                      where the subject was in frame A-1: the subject as seen
                      --stand-in-lag frames later, scaled by --stand-in-scale about its
                      feet (a shorter person on the same spot); from B+1 the subject is back
  --stand-in-lag L    (default 50)
  --stand-in-scale S  (default 0.85)

Track ids, as trackers write them (phd_fit reads none of them):
  --ids               each person gets OpenPose's "person_id": [id], one id per person over
                      the video (the subject 0, the people detected 1, 2, ... in their order
                      in the file, the companion 10, the passer-by 11, the stand-in 12)
  --id-swap A:B       with --ids / --alphapose: in frames A..B the subject's id and the first
                      other person's are exchanged (the subject alone gets id 99)
  --alphapose         write AlphaPose's one results file instead (keypoints_alphapose/
                      alphapose-results.json: Halpe-26 from BODY_25B, "image_id", "score",
                      "box" x, y, w, h, "idx" the track id; frames with nobody left out)

Frames (images) are not copied. Standard library only.
Examples: --passer 40 ; --companion 350 ; --companion 350 --companion-swap 45:55 ;
--stand-in 40:59 ; --companion 350 --ids --id-swap 30:34
"""
import argparse
import copy
import json
import math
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


def seen(pts):
    return [q for q in pts if q[2] > 0]


def centre(pts):
    """The median point of the points seen (one stray point does not move it)."""
    q = seen(pts)
    xs, ys = sorted(p[0] for p in q), sorted(p[1] for p in q)
    return xs[len(xs) // 2], ys[len(ys) // 2]


def box(pts):
    q = seen(pts)
    return min(p[0] for p in q), min(p[1] for p in q), max(p[0] for p in q), max(p[1] for p in q)


def moved(pts, s, ax, ay, tx, ty):
    """Each point seen scaled by s about (ax, ay), which goes to (tx, ty)."""
    return [[tx + s * (x - ax), ty + s * (y - ay), c] if c > 0 else [x, y, c] for x, y, c in pts]


def in_image(pts, cam):
    return [q if q[2] > 0 and 0 <= q[0] < cam["width"] and 0 <= q[1] < cam["height"] else drop(q) for q in pts]


def occluded(pts, b):
    """pts without the points inside box b (x0, y0, x1, y1): hidden by someone in front."""
    return [drop(q) if q[2] > 0 and b[0] <= q[0] <= b[2] and b[1] <= q[1] <= b[3] else q for q in pts]


def span(text):
    a, b = (int(v) for v in text.split(":"))
    return a, b


class Others:
    """The copies of the subject that stand for other people (--passer, --companion,
    --stand-in), from the source's subject points of every kept frame."""

    def __init__(self, args, subjects, cam):
        # A point at x = 0 or y = 0 is a detector's stray (a nose at the image's edge): not copied.
        subjects = [[drop(q) if q[0] <= 0 or q[1] <= 0 else q for q in pts] if pts else None for pts in subjects]
        self.a, self.subjects, self.cam = args, subjects, cam
        self.n = len(subjects)
        if args.stand_in:
            a, _ = span(args.stand_in)
            prev = next((subjects[f] for f in range(a - 1, -1, -1) if subjects[f]), None)
            self.stand_spot = (centre(prev)[0], box(prev)[3]) if prev else None

    def lagged(self, frame, lag):
        """The subject of frame + lag, the video run back and forth (no jump in the pose at
        its end), or of the next frame that has one."""
        for k in range(self.n):
            i = (frame + lag + k) % max(1, 2 * self.n - 2)
            pts = self.subjects[i if i < self.n else 2 * self.n - 2 - i]
            if pts:
                return pts
        return None

    def subject_hidden(self, frame):
        if not self.a.stand_in:
            return False
        a, b = span(self.a.stand_in)
        return a <= frame <= b

    def copies(self, frame, subject):
        """[(kind, points)] for frame; subject: its points this frame (None: not in view)."""
        a, out = self.a, []
        here = self.subjects[frame]
        if a.passer:
            start, length = (a.passer.split(":") + ["15"])[:2]
            start, length = int(start), int(length)
            if start <= frame < start + length and here:
                src = self.lagged(frame, a.passer_lag)
                sx, sy = centre(src)
                t = (frame - start) / max(1, length - 1)
                x = centre(here)[0] + (t - 0.5) * 1.5 * self.cam["width"]
                out.append(("passer", moved(src, a.passer_scale, sx, self.cam["cy"], x, self.cam["cy"])))
        if a.companion is not None and here:
            src = self.lagged(frame, a.companion_lag)
            sx, sy = centre(src)
            hx, hy = centre(here)
            dx, s, behind = a.companion, a.companion_scale, False
            if a.companion_swap:
                p, q = span(a.companion_swap)
                if frame >= p:
                    t = min(1.0, (frame - p) / max(1, q - p))
                    dx = a.companion * math.cos(math.pi * t)
                    s *= 1 - 0.1 * math.sin(math.pi * t)
                    behind = frame <= q
            pts = moved(src, s, sx, sy, hx + dx, hy)
            if behind and subject and seen(subject):
                pts = occluded(pts, box(subject))
            out.append(("companion", pts))
        if self.subject_hidden(frame) and self.stand_spot:
            src = self.lagged(frame, a.stand_in_lag)
            out.append(("stand-in", moved(src, a.stand_in_scale, centre(src)[0], box(src)[3], *self.stand_spot)))
        return [(k, in_image(p, self.cam)) for k, p in out if len(seen(in_image(p, self.cam))) >= 3]


# Halpe-26 from BODY_25B: 0-16 COCO, 17 head top, 18 neck, 19 mid-hip, 20-25 big toes, small
# toes, heels (left, right).
HALPE_FROM_B25B = list(range(17)) + [18, 17, None, 19, 22, 20, 23, 21, 24]


def halpe26(pts):
    out = []
    for k in HALPE_FROM_B25B:
        if k is None:
            l, r = pts[11], pts[12]
            out.append([(l[0] + r[0]) / 2, (l[1] + r[1]) / 2, min(l[2], r[2])] if l[2] > 0 and r[2] > 0 else [0.0, 0.0, 0.0])
        else:
            out.append(pts[k] if k < len(pts) else [0.0, 0.0, 0.0])
    return out


def alphapose_entry(image, pts, track_id):
    q = seen(pts)
    x0, y0, x1, y1 = box(pts)
    return {"image_id": image, "category_id": 1, "keypoints": [v for p in halpe26(pts) for v in p],
            "score": sum(p[2] for p in q) / len(q), "box": [x0, y0, x1 - x0, y1 - y0], "idx": track_id}


ID_OF_KIND = {"companion": 10, "passer": 11, "stand-in": 12}


def with_ids(args, frame, people):
    """people [(kind, points)] -> their track ids (the subject 0; --id-swap exchanges it)."""
    ids, others = [], 0
    for kind, _ in people:
        if kind == "subject":
            ids.append(0)
        elif kind == "other":
            others += 1
            ids.append(others)
        else:
            ids.append(ID_OF_KIND[kind])
    if args.id_swap:
        a, b = span(args.id_swap)
        if a <= frame <= b and 0 in ids:
            s = ids.index(0)
            o = next((i for i in range(len(ids)) if i != s), None)
            if o is None:
                ids[s] = 99
            else:
                ids[s], ids[o] = ids[o], ids[s]
    return ids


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
    p.add_argument("--passer")
    p.add_argument("--passer-scale", type=float, default=1.4)
    p.add_argument("--passer-lag", type=int, default=50)
    p.add_argument("--companion", type=float)
    p.add_argument("--companion-lag", type=int, default=30)
    p.add_argument("--companion-scale", type=float, default=1)
    p.add_argument("--companion-swap")
    p.add_argument("--first-other", action="store_true")
    p.add_argument("--stand-in")
    p.add_argument("--stand-in-lag", type=int, default=50)
    p.add_argument("--stand-in-scale", type=float, default=0.85)
    p.add_argument("--ids", action="store_true")
    p.add_argument("--id-swap")
    p.add_argument("--alphapose", action="store_true")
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
    kp_dst = os.path.join(args.dst, "keypoints_alphapose" if args.alphapose else "keypoints_body25b")
    os.makedirs(kp_dst, exist_ok=True)
    save(os.path.join(args.dst, "camera.json"), new_cam)
    stem = names[0].rsplit(".", 2)[0] if names[0].count(".") >= 2 else "frame"
    docs = [load(os.path.join(kp_src, names[i])) for i in kept]
    subj = [subject_index(d.get("people", []), truth["frames"][i], cam) if i < len(truth["frames"]) else None for d, i in zip(docs, kept)]
    others = Others(args, [points(d["people"][s]) if s is not None else None for d, s in zip(docs, subj)], cam)
    results = []  # --alphapose: every frame's people
    for new_i, old_i in enumerate(kept):
        doc, s = docs[new_i], subj[new_i]
        people = doc.get("people", [])
        frame_people = []  # (kind, points, the person's other fields)
        for i, person in enumerate(people):
            if args.alone and i != s:
                continue
            if i == s and others.subject_hidden(new_i):
                continue
            pts = points(person)
            border = out_of_view_border(args, new_i, pts) if (i == s or args.everyone) else None
            if border == float("-inf"):
                continue
            if i == s:
                pts = v.subject(pts, new_i, border)
            elif border is not None:
                pts = [drop(q) if q[0] > border else q for q in pts]
            frame_people.append(("subject" if i == s else "other", pts, person))
        sub = next((p for k, p, _ in frame_people if k == "subject"), None)
        template = people[s] if s is not None else {}
        copies = [(k, p, template) for k, p in others.copies(new_i, sub)]
        for kind, pts, _ in copies:  # a passer-by in front hides what its box covers
            if kind == "passer":
                frame_people = [(k, occluded(p, box(pts)) if k == "subject" else p, d) for k, p, d in frame_people]
        frame_people = [e for e in frame_people if e[0] != "subject" or len(seen(e[1])) >= 3]
        frame_people = copies + frame_people if args.first_other else frame_people + copies
        ids = with_ids(args, new_i, [(k, p) for k, p, _ in frame_people])
        name = "%s.%04d" % (stem, old_i if args.keep_numbers else new_i)
        doc["people"] = []
        for (kind, pts, fields), track_id in zip(frame_people, ids):
            pts = v.everyone(pts, row)
            if args.alphapose:
                if seen(pts):
                    results.append(alphapose_entry(name + ".jpg", pts, track_id))
                continue
            person = copy.deepcopy(fields)
            set_points(person, pts)
            if args.ids:
                person["person_id"] = [track_id]
            doc["people"].append(person)
        if not args.alphapose:
            save(os.path.join(kp_dst, name + ".json"), doc)
    if args.alphapose:
        save(os.path.join(kp_dst, "alphapose-results.json"), results)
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
