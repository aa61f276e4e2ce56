#!/usr/bin/env python3
"""Synthetic sky + drone renderer for training a 1-class YOLO-OBB detector.

The Rust renderer (`sim-net render`) follows the same specification, so the
model sees at test time what it was trained on.  The specification:

Coordinates are continuous image pixels: u to the right, v down, origin at the
top-left corner of the image; pixel (i, j) covers u in [i, i+1), v in [j, j+1),
so its centre is (i + 0.5, j + 0.5).  An image of width w spans u in [0, w].

A drone is given by centre (cx, cy), span s (px), image roll r (rad, angle of
the long axis from +u towards +v, i.e. clockwise on screen) and pitch
magnitude q in [0, pi/2]:

* oriented box: long side W = s, short side H = s * (1 + |sin q|) / 3;
* local coordinates a (along the long axis) and b (across):
  pixel = (cx, cy) + a * (cos r, sin r) + b * (-sin r, cos r);
* parts, all filled with one grey level g (uniform in [25, 80] per drone):
  - two rotor discs: ellipses at a = +-0.36 W, b = 0, semi-axes 0.14 W (along a)
    and 0.5 H (along b);
  - arm bar: a in [-0.36 W, 0.36 W], |b| <= max(0.08 H, 0.5 px);
  - body: ellipse at (0, 0), semi-axes 0.16 W and 0.40 H;
  so the silhouette's tight oriented box is exactly W x H at angle r.
* anti-aliasing: coverage is estimated on a 4 x 4 grid of sub-samples per
  pixel, at offsets (k + 0.5) / 4, k = 0..3; the pixel becomes
  bg * (1 - coverage) + g * coverage.

Image composition, in this order:
 1. sky: vertical linear gradient (per row v: t = (v + 0.5) / h) from a top
    colour BGR ~ U(170-230, 120-190, 70-140) to a bottom colour
    BGR ~ U(200-250, 180-235, 150-220);
 2. 0-3 clouds: filled ellipses (semi-axes 0.08-0.35 of the image width /
    0.04-0.15 of the width, random angle) of near-white colour (235-255 per
    channel), alpha 0.2-0.6, the mask blurred with a Gaussian of sigma equal to
    0.35 of the smaller semi-axis;
 3. distractors (never labelled): 0-3 birds, each either a "V" of two dark
    strokes (length 3-12 px, thickness 1-2 px, half-opening 20-70 deg) or a small
    dark ellipse blob (major axis 2-10 px, aspect 0.3-1); plus with
    probability 0.2 a dark irregular blob 8-30 px across (polygon of 5-9
    vertices at random radii around a centre).  Dark = grey 15-90.
    Distractors are placed away from the drones' boxes;
 4. drones (0 with p 0.1, 1 with p 0.8, 2 with p 0.1, never overlapping);
    span log-uniform in [8, 90] px; roll 70 % U[-45, 45] deg, 30 %
    U[-90, 90) deg; pitch magnitude U[0, 45] deg; centre uniform such that the
    four box corners stay inside the image;
 5. with probability 0.3 a 3 x 3 Gaussian blur (cv2 sigma 0 -> 0.8);
 6. Gaussian pixel noise, sigma U[1, 4] (per pixel and channel), then rounding
    and clipping to uint8.

Labels follow the ultralytics OBB format: one line per drone,
`0 x1 y1 x2 y2 x3 y3 x4 y4` with the corners normalised by image width/height.
The corners are listed in the order (+W/2, +H/2), (-W/2, +H/2), (-W/2, -H/2),
(+W/2, -H/2) in local (a, b) coordinates.

Command line:  python drone_render.py --out DIR --train N --val M --seed S
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass, field

import cv2
import numpy as np

SUPERSAMPLE = 4


@dataclass
class Drone:
    cx: float
    cy: float
    span: float  # W, px
    roll: float  # rad
    pitch: float  # rad, magnitude
    grey: float = 50.0

    @property
    def w(self) -> float:
        return self.span

    @property
    def h(self) -> float:
        return self.span * (1.0 + abs(math.sin(self.pitch))) / 3.0

    def corners(self) -> np.ndarray:
        """4 x 2 array of box corners in pixels."""
        c, s = math.cos(self.roll), math.sin(self.roll)
        hw, hh = self.w / 2.0, self.h / 2.0
        out = []
        for a, b in ((hw, hh), (-hw, hh), (-hw, -hh), (hw, -hh)):
            out.append((self.cx + a * c - b * s, self.cy + a * s + b * c))
        return np.array(out, dtype=np.float64)


@dataclass
class Scene:
    image: np.ndarray  # HxWx3 uint8 BGR
    drones: list = field(default_factory=list)


def drone_coverage(d: Drone, width: int, height: int):
    """Anti-aliased coverage of a drone silhouette.

    Returns (x0, y0, cov) where cov is a float32 array for the pixel window
    starting at (x0, y0), or None if the drone is outside the image.
    """
    W, H = d.w, d.h
    r = 0.5 * math.hypot(W, H) + 1.0
    x0 = max(int(math.floor(d.cx - r)), 0)
    y0 = max(int(math.floor(d.cy - r)), 0)
    x1 = min(int(math.ceil(d.cx + r)), width)
    y1 = min(int(math.ceil(d.cy + r)), height)
    if x1 <= x0 or y1 <= y0:
        return None
    n = SUPERSAMPLE
    offs = (np.arange(n) + 0.5) / n
    us = (np.arange(x0, x1)[:, None] + offs[None, :]).reshape(-1)
    vs = (np.arange(y0, y1)[:, None] + offs[None, :]).reshape(-1)
    du = us[None, :] - d.cx
    dv = vs[:, None] - d.cy
    c, s = math.cos(d.roll), math.sin(d.roll)
    a = du * c + dv * s
    b = -du * s + dv * c
    ra, rb = 0.14 * W, 0.5 * H
    inside = ((a - 0.36 * W) / ra) ** 2 + (b / rb) ** 2 <= 1.0
    inside |= ((a + 0.36 * W) / ra) ** 2 + (b / rb) ** 2 <= 1.0
    half_bar = max(0.08 * H, 0.5)
    inside |= (np.abs(a) <= 0.36 * W) & (np.abs(b) <= half_bar)
    inside |= (a / (0.16 * W)) ** 2 + (b / (0.40 * H)) ** 2 <= 1.0
    ny, nx = y1 - y0, x1 - x0
    cov = inside.reshape(ny, n, nx, n).mean(axis=(1, 3)).astype(np.float32)
    return x0, y0, cov


def draw_drone(img: np.ndarray, d: Drone) -> None:
    """Composite a drone onto a float32 BGR image in place."""
    h, w = img.shape[:2]
    res = drone_coverage(d, w, h)
    if res is None:
        return
    x0, y0, cov = res
    win = img[y0:y0 + cov.shape[0], x0:x0 + cov.shape[1]]
    a = cov[..., None]
    win[...] = win * (1.0 - a) + d.grey * a


def sky(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    top = np.array([rng.uniform(170, 230), rng.uniform(120, 190), rng.uniform(70, 140)])
    bot = np.array([rng.uniform(200, 250), rng.uniform(180, 235), rng.uniform(150, 220)])
    t = ((np.arange(height) + 0.5) / height)[:, None, None]
    img = top[None, None, :] * (1 - t) + bot[None, None, :] * t
    img = np.broadcast_to(img, (height, width, 3)).astype(np.float32).copy()
    for _ in range(int(rng.integers(0, 4))):
        ax = rng.uniform(0.08, 0.35) * width
        ay = rng.uniform(0.04, 0.15) * width
        cx, cy = rng.uniform(0, width), rng.uniform(0, height)
        ang = rng.uniform(0, 180)
        mask = np.zeros((height, width), np.float32)
        cv2.ellipse(mask, (int(cx), int(cy)), (max(int(ax), 1), max(int(ay), 1)), ang, 0, 360, 1.0, -1, cv2.LINE_AA)
        sigma = max(0.35 * min(ax, ay), 1.0)
        mask = cv2.GaussianBlur(mask, (0, 0), sigma)
        alpha = rng.uniform(0.2, 0.6)
        col = np.array([rng.uniform(235, 255) for _ in range(3)], np.float32)
        m = (alpha * mask)[..., None]
        img = img * (1 - m) + col * m
    return img


def _far_from(x: float, y: float, rad: float, drones) -> bool:
    for d in drones:
        if math.hypot(x - d.cx, y - d.cy) < rad + 0.5 * math.hypot(d.w, d.h) + 2:
            return False
    return True


def draw_distractors(rng: np.random.Generator, img: np.ndarray, drones) -> None:
    h, w = img.shape[:2]

    def place(rad):
        for _ in range(20):
            x, y = rng.uniform(rad, w - rad), rng.uniform(rad, h - rad)
            if _far_from(x, y, rad, drones):
                return x, y
        return None

    sh = 4  # cv2 fixed-point shift for sub-pixel positions
    f = float(1 << sh)
    for _ in range(int(rng.integers(0, 4))):
        g = float(rng.uniform(15, 90))
        col = (g, g, g)
        if rng.random() < 0.5:
            length = rng.uniform(3, 12)
            thick = int(rng.integers(1, 3))
            p = place(length + 2)
            if p is None:
                continue
            x, y = p
            heading = rng.uniform(-math.pi, math.pi)
            half = math.radians(rng.uniform(20, 70))
            apex = (int(x * f), int(y * f))
            for sgn in (-1, 1):
                ang = heading + math.pi + sgn * half
                end = (int((x + length * math.cos(ang)) * f), int((y + length * math.sin(ang)) * f))
                cv2.line(img, apex, end, col, thick, cv2.LINE_AA, sh)
        else:
            major = rng.uniform(2, 10)
            minor = major * rng.uniform(0.3, 1.0)
            p = place(major)
            if p is None:
                continue
            x, y = p
            cv2.ellipse(img, (int(x * f), int(y * f)), (max(int(major / 2 * f), 1), max(int(minor / 2 * f), 1)),
                        rng.uniform(0, 180), 0, 360, col, -1, cv2.LINE_AA, sh)
    if rng.random() < 0.2:
        size = rng.uniform(8, 30)
        p = place(size / 2 + 1)
        if p is not None:
            x, y = p
            nv = int(rng.integers(5, 10))
            angs = np.sort(rng.uniform(0, 2 * math.pi, nv))
            rads = rng.uniform(0.3, 1.0, nv) * size / 2
            pts = np.stack([x + rads * np.cos(angs), y + rads * np.sin(angs)], 1)
            g = float(rng.uniform(15, 90))
            cv2.fillPoly(img, [np.round(pts * f).astype(np.int32)], (g, g, g), cv2.LINE_AA, sh)


def sample_drone(rng: np.random.Generator, width: int, height: int,
                 span_range=(8.0, 90.0)) -> Drone | None:
    span = math.exp(rng.uniform(math.log(span_range[0]), math.log(span_range[1])))
    if rng.random() < 0.7:
        roll = math.radians(rng.uniform(-45, 45))
    else:
        roll = math.radians(rng.uniform(-90, 90))
    pitch = math.radians(rng.uniform(0, 45))
    d = Drone(0.0, 0.0, span, roll, pitch, float(rng.uniform(25, 80)))
    c = d.corners()
    ex = np.abs(c[:, 0]).max()
    ey = np.abs(c[:, 1]).max()
    if 2 * ex >= width or 2 * ey >= height:
        return None
    d.cx = float(rng.uniform(ex, width - ex))
    d.cy = float(rng.uniform(ey, height - ey))
    return d


def _overlap(a: Drone, b: Drone) -> bool:
    return math.hypot(a.cx - b.cx, a.cy - b.cy) < 0.5 * (math.hypot(a.w, a.h) + math.hypot(b.w, b.h)) + 2


def render_scene(rng: np.random.Generator, width: int = 320, height: int = 320,
                 n_drones: int | None = None, drones: list | None = None) -> Scene:
    """Render one image.  Either give `drones` explicitly or let them be sampled."""
    img = sky(rng, width, height)
    if drones is None:
        if n_drones is None:
            u = rng.random()
            n_drones = 0 if u < 0.1 else (1 if u < 0.9 else 2)
        drones = []
        tries = 0
        while len(drones) < n_drones and tries < 100:
            tries += 1
            d = sample_drone(rng, width, height)
            if d is None or any(_overlap(d, o) for o in drones):
                continue
            drones.append(d)
    draw_distractors(rng, img, drones)
    for d in drones:
        draw_drone(img, d)
    if rng.random() < 0.3:
        img = cv2.GaussianBlur(img, (3, 3), 0)
    img = img + rng.normal(0.0, rng.uniform(1, 4), img.shape).astype(np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return Scene(out, drones)


def label_lines(scene: Scene) -> list:
    h, w = scene.image.shape[:2]
    lines = []
    for d in scene.drones:
        c = d.corners()
        vals = []
        for x, y in c:
            vals += [f"{x / w:.6f}", f"{y / h:.6f}"]
        lines.append("0 " + " ".join(vals))
    return lines


def write_split(out: str, split: str, n: int, rng: np.random.Generator, width: int, height: int) -> None:
    idir = os.path.join(out, "images", split)
    ldir = os.path.join(out, "labels", split)
    os.makedirs(idir, exist_ok=True)
    os.makedirs(ldir, exist_ok=True)
    for i in range(n):
        sc = render_scene(rng, width, height)
        name = f"{split}_{i:06d}"
        cv2.imwrite(os.path.join(idir, name + ".png"), sc.image)
        with open(os.path.join(ldir, name + ".txt"), "w") as f:
            f.write("".join(line + "\n" for line in label_lines(sc)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--train", type=int, default=2000)
    ap.add_argument("--val", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=320)
    args = ap.parse_args()
    out = os.path.abspath(args.out)
    # independent streams so that --val does not depend on --train
    rt, rv = (np.random.default_rng(s) for s in np.random.SeedSequence(args.seed).spawn(2))
    write_split(out, "train", args.train, rt, args.width, args.height)
    write_split(out, "val", args.val, rv, args.width, args.height)
    with open(os.path.join(out, "data.yaml"), "w") as f:
        f.write(f"path: {out}\ntrain: images/train\nval: images/val\nnames:\n  0: drone\n")
    print(f"wrote {args.train} train + {args.val} val images to {out}")


if __name__ == "__main__":
    main()
