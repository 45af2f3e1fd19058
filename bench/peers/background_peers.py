#!/usr/bin/env python3
"""skelstream's background model against OpenCV's MOG2, side by side in one
run, on the gray synthetic sequences (bench/src/bin/gray_sequence.rs): mask
quality against the true silhouette (F1 over the frames after the
bootstrap) and time per frame, single-threaded.

    python3 background_peers.py --bin ../../target/release/gray_sequence \
        [--backdrops texture,../corpus/cameraman.png] [--frames 300]

MOG2 is run as OpenCV's defaults (history 500, varThreshold 16, shadows
detected and counted as background), raw and with the same clean-up
skelstream applies (closing then opening by a 5x5 square), and with a
history as short as skelstream's bootstrap (so that both models are made
by the same frames), over the same frames, the empty scene's first.
skelstream's time is its whole segmentation (model and clean-up); MOG2's
is `apply` alone, and with its clean-up.
"""
import argparse
import json
import os
import subprocess
import tempfile
import time

import cv2
import numpy as np


def f1(mask, truth):
    m, t = mask > 0, truth > 0
    tp = np.count_nonzero(m & t)
    fp = np.count_nonzero(m & ~t)
    fn = np.count_nonzero(~m & t)
    return 2 * tp / max(2 * tp + fp + fn, 1)


def read(path):
    return cv2.imread(path, cv2.IMREAD_UNCHANGED)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="../../target/release/gray_sequence")
    ap.add_argument("--backdrops", default="texture,../corpus/cameraman.png,../corpus/chelsea.png")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--noise-sigma", type=float, default=8.0)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--model", default="arm3")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    kernel = np.ones((5, 5), np.uint8)
    print(f"| backdrop | {args.size} | skelstream F1 | MOG2 F1 | MOG2 + clean-up F1 "
          f"| MOG2 history = bootstrap, + clean-up F1 "
          f"| skelstream ms/frame (p50) | MOG2 ms/frame (p50) | MOG2 + clean-up ms | MOG2 / skelstream |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for backdrop in args.backdrops.split(","):
        with tempfile.TemporaryDirectory() as d:
            cmd = [args.bin, d, "--model", args.model, "--frames", str(args.frames),
                   "--noise-sigma", str(args.noise_sigma), "--size", args.size]
            if backdrop != "texture":
                cmd += ["--backdrop", backdrop]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            meta = json.load(open(os.path.join(d, "times.json")))
            boot, n = meta["bootstrap_frames"], meta["frames"]
            mog = cv2.createBackgroundSubtractorMOG2(detectShadows=True)
            # MOG2 with a history as short as skelstream's bootstrap, so
            # that its model is made by the same frames.
            short = cv2.createBackgroundSubtractorMOG2(history=boot, detectShadows=True)
            scores = {"skelstream": [], "mog2": [], "mog2+clean": [], "short": []}
            t_mog, t_clean = [], []
            for t in range(n):
                gray = read(os.path.join(d, f"gray-{t:04d}.pgm"))
                t0 = time.perf_counter_ns()
                fg = mog.apply(gray)
                t1 = time.perf_counter_ns()
                fs = short.apply(gray)
                fs = np.where(fs == 255, 255, 0).astype(np.uint8)
                fs = cv2.morphologyEx(cv2.morphologyEx(fs, cv2.MORPH_CLOSE, kernel),
                                      cv2.MORPH_OPEN, kernel)
                fg = np.where(fg == 255, 255, 0).astype(np.uint8)  # 127: shadow
                t1b = time.perf_counter_ns()
                cleaned = cv2.morphologyEx(cv2.morphologyEx(fg, cv2.MORPH_CLOSE, kernel),
                                           cv2.MORPH_OPEN, kernel)
                t2 = time.perf_counter_ns()
                if t < boot:
                    continue
                t_mog.append(t1 - t0)
                t_clean.append((t1 - t0) + (t2 - t1b))
                truth = read(os.path.join(d, f"truth-{t:04d}.pgm"))
                ours = read(os.path.join(d, f"mask-{t:04d}.pgm"))
                scores["skelstream"].append(f1(ours, truth))
                scores["mog2"].append(f1(fg, truth))
                scores["mog2+clean"].append(f1(cleaned, truth))
                scores["short"].append(f1(fs, truth))
            ours_ns = float(np.median(meta["segment_ns"][boot:]))
            mog_ns, clean_ns = float(np.median(t_mog)), float(np.median(t_clean))
            name = os.path.basename(backdrop)
            print(f"| {name} | {args.frames} frames, noise {args.noise_sigma} "
                  f"| {np.mean(scores['skelstream']):.3f} | {np.mean(scores['mog2']):.3f} "
                  f"| {np.mean(scores['mog2+clean']):.3f} | {np.mean(scores['short']):.3f} "
                  f"| {ours_ns / 1e6:.2f} "
                  f"| {mog_ns / 1e6:.2f} | {clean_ns / 1e6:.2f} | {mog_ns / ours_ns:.1f}x |")


if __name__ == "__main__":
    main()
