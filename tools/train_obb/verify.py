#!/usr/bin/env python3
"""Check an exported drone-OBB ONNX model against fresh renders, the way the edge node uses it.

    python verify.py ../../models/drone-obb-320.onnx            # 320x320 renders
    python verify.py ../../models/drone-obb-640.onnx            # 640x360 renders
    python verify.py MODEL --width 640 --height 360 --n 300 --seed 777

Pipeline (independent of ultralytics, only onnxruntime + numpy + cv2):
  letterbox (resize keeping aspect, pad 114 centred) -> BGR->RGB -> /255 -> CHW float32;
  raw output (1, 4+nc+1, N) rows: cx, cy, w, h (input px), class score (sigmoid applied), angle (rad);
  canonicalise (w < h -> swap, angle += pi/2; wrap angle to [-pi/2, pi/2));
  rotated NMS (polygon IoU); match to truth at IoU > 0.5.
Reports detection rate, false positives, centre error median (px) and roll error median (deg,
pi-periodic) for all drones and for spans >= 16 px, the raw angle range, the (w, h) convention
of the raw output, and the per-frame onnxruntime time (session.run only) at --threads threads.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import cv2
import numpy as np
import onnxruntime as ort

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from drone_render import render_scene  # noqa: E402


def letterbox(img: np.ndarray, size: int):
    h, w = img.shape[:2]
    r = min(size / h, size / w)
    nw, nh = int(round(w * r)), int(round(h * r))
    if (nw, nh) != (w, h):
        img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
    dw, dh = (size - nw) / 2, (size - nh) / 2
    top, left = int(round(dh - 0.1)), int(round(dw - 0.1))
    out = np.full((size, size, 3), 114, np.uint8)
    out[top:top + nh, left:left + nw] = img
    x = out[:, :, ::-1].transpose(2, 0, 1).astype(np.float32) / 255.0
    return np.ascontiguousarray(x[None]), r, left, top


def wrap_half_pi(a):
    """Wrap to [-pi/2, pi/2)."""
    return (a + math.pi / 2) % math.pi - math.pi / 2


def canonicalise(w, h, t):
    swap = w < h
    w2 = np.where(swap, h, w)
    h2 = np.where(swap, w, h)
    t2 = wrap_half_pi(np.where(swap, t + math.pi / 2, t))
    return w2, h2, t2


def rot_iou(a, b) -> float:
    """IoU of two boxes (cx, cy, w, h, theta_rad)."""
    ra = ((a[0], a[1]), (a[2], a[3]), math.degrees(a[4]))
    rb = ((b[0], b[1]), (b[2], b[3]), math.degrees(b[4]))
    flag, pts = cv2.rotatedRectangleIntersection(ra, rb)
    if flag == cv2.INTERSECT_NONE or pts is None:
        return 0.0
    inter = cv2.contourArea(cv2.convexHull(pts))
    union = a[2] * a[3] + b[2] * b[3] - inter
    return float(inter / union) if union > 0 else 0.0


def nms(boxes, scores, iou_thr):
    order = np.argsort(-scores)
    keep = []
    for i in order:
        if all(rot_iou(boxes[i], boxes[j]) <= iou_thr for j in keep):
            keep.append(i)
    return keep


def decode(out, conf, r, padx, pady, iou_thr):
    p = out[0]  # (6, N)
    scores = p[4]
    m = scores > conf
    raw = p[:, m]
    cx = (raw[0] - padx) / r
    cy = (raw[1] - pady) / r
    w, h = raw[2] / r, raw[3] / r
    w, h, t = canonicalise(w, h, raw[5])
    boxes = np.stack([cx, cy, w, h, t], 1)
    keep = nms(boxes, raw[4], iou_thr)
    return boxes[keep], raw[4][keep], raw[:, keep]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("model")
    ap.add_argument("--n", type=int, default=300, help="number of rendered frames")
    ap.add_argument("--seed", type=int, default=12345, help="render seed (the training set used 0)")
    ap.add_argument("--width", type=int, default=None, help="frame width (default 320 for a 320 model, else 640)")
    ap.add_argument("--height", type=int, default=None, help="frame height (default 320 for a 320 model, else 360)")
    ap.add_argument("--conf", type=float, default=0.25)
    ap.add_argument("--nms-iou", type=float, default=0.45)
    ap.add_argument("--match-iou", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    so = ort.SessionOptions()
    so.intra_op_num_threads = args.threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    size = int(inp.shape[2])
    out_shape = sess.get_outputs()[0].shape
    width = args.width or (320 if size == 320 else 640)
    height = args.height or (320 if size == 320 else 360)
    print(f"model {args.model}: input {inp.name} {inp.shape}, output {sess.get_outputs()[0].name} {out_shape}")
    print(f"frames {width}x{height}, n={args.n}, seed={args.seed}, conf>{args.conf}, threads={args.threads}")

    rng = np.random.default_rng(args.seed)
    rows = []  # per truth drone: span, matched, centre err, roll err
    n_fp = 0
    n_det = 0
    times = []
    raw_all_min, raw_all_max = math.inf, -math.inf
    raw_det = []
    w_ge_h = 0
    for _ in range(args.n):
        sc = render_scene(rng, width, height)
        x, r, padx, pady = letterbox(sc.image, size)
        t0 = time.perf_counter()
        out = sess.run(None, {inp.name: x})[0]
        times.append(time.perf_counter() - t0)
        raw_all_min = min(raw_all_min, float(out[0, 5].min()))
        raw_all_max = max(raw_all_max, float(out[0, 5].max()))
        boxes, scores, raw = decode(out, args.conf, r, padx, pady, args.nms_iou)
        n_det += len(boxes)
        raw_det += list(raw[5])
        w_ge_h += int((raw[2] >= raw[3]).sum())
        used = set()
        for d in sc.drones:
            truth = (d.cx, d.cy, d.w, d.h, d.roll)
            best, bi = 0.0, -1
            for i, b in enumerate(boxes):
                if i in used:
                    continue
                iou = rot_iou(truth, b)
                if iou > best:
                    best, bi = iou, i
            if best > args.match_iou:
                used.add(bi)
                b = boxes[bi]
                ce = math.hypot(b[0] - d.cx, b[1] - d.cy)
                re = abs(math.degrees(wrap_half_pi(b[4] - d.roll)))
                rows.append((d.span, True, ce, re))
            else:
                rows.append((d.span, False, math.nan, math.nan))
        n_fp += len(boxes) - len(used)

    rows = np.array(rows, dtype=np.float64).reshape(-1, 4)
    for label, sel in (("span >= 16 px", rows[:, 0] >= 16), ("all spans", np.ones(len(rows), bool)),
                       ("span < 16 px", rows[:, 0] < 16)):
        sub = rows[sel]
        if len(sub) == 0:
            continue
        hit = sub[:, 1] > 0
        print(f"{label:>14}: drones {len(sub):4d}  detection rate {hit.mean():.3f}  "
              f"centre err median {np.median(sub[hit, 2]) if hit.any() else math.nan:.2f} px  "
              f"roll err median {np.median(sub[hit, 3]) if hit.any() else math.nan:.2f} deg  "
              f"(p90 {np.percentile(sub[hit, 3], 90) if hit.any() else math.nan:.2f} deg)")
    print(f"false positives: {n_fp} in {args.n} frames ({n_fp / args.n:.3f}/frame), detections kept {n_det}")
    if raw_det:
        rd = np.array(raw_det)
        print(f"raw angle, kept detections: [{rd.min():.4f}, {rd.max():.4f}] rad "
              f"([{math.degrees(rd.min()):.1f}, {math.degrees(rd.max()):.1f}] deg)")
        print(f"raw (w >= h) in kept detections: {w_ge_h}/{len(rd)}")
    print(f"raw angle, all anchors: [{raw_all_min:.4f}, {raw_all_max:.4f}] rad "
          f"(expected within [-pi/4, 3pi/4) = [{-math.pi / 4:.4f}, {3 * math.pi / 4:.4f}))")
    t = np.array(times[3:] if len(times) > 6 else times) * 1e3
    print(f"onnxruntime session.run: median {np.median(t):.2f} ms, mean {t.mean():.2f} ms per frame "
          f"({args.threads} thread{'s' if args.threads != 1 else ''})")


if __name__ == "__main__":
    main()
