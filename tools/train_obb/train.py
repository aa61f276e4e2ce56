#!/usr/bin/env python3
"""Train the small 1-class YOLO11-OBB drone detector on CPU and export it to ONNX.

    python train.py --data /work/obb-data/data.yaml --project /work/obb-runs \
        --epochs 40 --time 0.75 --models-dir ../../models

Trains from model.yaml (no pretrained weights, nothing downloaded), then exports
best.pt twice with simplify=False, dynamic=False: at imgsz 320 and at imgsz 640
(same weights), copying them to MODELS_DIR/drone-obb-320.onnx and
MODELS_DIR/drone-obb-640.onnx.

Set YOLO_OFFLINE=1 and YOLO_CONFIG_DIR (with Arial.ttf / Arial.Unicode.ttf in
$YOLO_CONFIG_DIR/Ultralytics/) before running; see README.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

os.environ.setdefault("YOLO_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "2")  # ultralytics sets 1 otherwise

import torch  # noqa: E402

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="/work/obb-data/data.yaml")
    ap.add_argument("--project", default="/work/obb-runs")
    ap.add_argument("--name", default="drone-obb")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--time", type=float, default=0.0,
                    help="training time limit in hours (ultralytics time=; re-plans the epoch count to fit)")
    ap.add_argument("--patience", type=int, default=10)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models-dir", default=str(HERE.parent.parent / "models"))
    ap.add_argument("--export-only", default=None, metavar="PT", help="skip training, export this .pt")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    import ultralytics.utils.torch_utils as tu
    from ultralytics import YOLO

    # select_device() calls torch.set_num_threads(NUM_THREADS) with NUM_THREADS = cpu_count - 1
    # (= 1 on a 2-core machine); pin it to the requested count instead.
    tu.NUM_THREADS = args.threads

    if args.export_only:
        best = Path(args.export_only)
    else:
        model = YOLO(str(HERE / "model.yaml"), task="obb")
        t0 = time.time()
        model.train(
            data=args.data,
            epochs=args.epochs,
            time=args.time or None,
            patience=args.patience,
            batch=args.batch,
            imgsz=320,
            device="cpu",
            workers=0,
            pretrained=False,
            amp=False,
            plots=False,
            cache="ram",
            project=args.project,
            name=args.name,
            exist_ok=True,
            seed=args.seed,
            scale=0.3,  # keep drone spans close to the rendered distribution
            degrees=0.0,  # roll is already sampled by the renderer
            verbose=True,
        )
        print(f"training wall time: {time.time() - t0:.0f} s")
        best = Path(model.trainer.best)

    models_dir = Path(args.models_dir)
    models_dir.mkdir(parents=True, exist_ok=True)
    for imgsz in (320, 640):
        m = YOLO(str(best), task="obb")
        out = m.export(format="onnx", imgsz=imgsz, simplify=False, dynamic=False, device="cpu")
        dst = models_dir / f"drone-obb-{imgsz}.onnx"
        shutil.copyfile(out, dst)
        print(f"exported {dst} ({dst.stat().st_size / 1e6:.2f} MB)")
    n_params = sum(p.numel() for p in YOLO(str(best), task="obb").model.parameters())
    print(f"parameters: {n_params}")


if __name__ == "__main__":
    main()
