"""skelstream's skeletons against scikit-image and OpenCV on the same masks:
extraction, pruning and graph (skelstream) against skimage's skeletonize
and medial_axis and OpenCV's ximgproc thinning (extraction only), single-
threaded, side by side in one run. Writes <out>.json and <out>.md."""

import argparse
import json
import os
import subprocess
import time

import cv2
import numpy as np
import skimage
from skimage.morphology import medial_axis, skeletonize

from distmap_peers import corpus, cpu_model, group, median_us

cv2.setNumThreads(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skelstream", required=True)
    ap.add_argument("--masks", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--sizes", default="", help="only these sizes, e.g. 640x480,1280x720")
    ap.add_argument("--methods", default="medial,zhang-suen,guo-hall")
    args = ap.parse_args()
    rows = []
    for mask_name, res, path in corpus(args.masks, args.sizes):
        m = cv2.imread(path, cv2.IMREAD_GRAYSCALE) != 0
        h, w = m.shape
        for method in args.methods.split(","):
            line = subprocess.run([args.skelstream, "skeleton", path, "--method", method, "--repeat", str(args.runs)],
                                  check=True, capture_output=True, text=True).stdout
            ours = json.loads(line)["median_us"]
            peers = [("skimage skeletonize", lambda: skeletonize(m))]
            if method == "medial":
                peers.append(("skimage medial_axis", lambda: medial_axis(m)))
            if method == "zhang-suen":
                u8 = m.astype(np.uint8) * 255
                peers.append(("opencv ximgproc thinning ZHANGSUEN", lambda: cv2.ximgproc.thinning(u8, thinningType=cv2.ximgproc.THINNING_ZHANGSUEN)))
            if method == "guo-hall":
                u8 = m.astype(np.uint8) * 255
                peers.append(("opencv ximgproc thinning GUOHALL", lambda: cv2.ximgproc.thinning(u8, thinningType=cv2.ximgproc.THINNING_GUOHALL)))
            for peer, fn in peers:
                theirs = median_us(fn, args.runs)
                rows.append({"mask": mask_name, "foreground": float(m.mean()), "resolution": res,
                             "method": method, "peer": peer,
                             "skelstream_us": ours, "peer_us": theirs, "speedup": theirs / ours})
    date = time.strftime("%Y-%m-%d")
    report = {"machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "skimage": skimage.__version__, "opencv": cv2.__version__},
              "date": date, "runs": args.runs,
              "note": "medians of one run on a possibly shared machine; compare the ratios", "rows": rows}
    with open(args.out + ".json", "w") as f:
        json.dump(report, f, indent=2)
    lines = [f"# Skeletons against peers ({date})", "",
             f"{report['machine']['cpu']}, {os.cpu_count()} cores; scikit-image {skimage.__version__}, OpenCV {cv2.__version__}; "
             f"median of {args.runs} runs; skelstream = extraction + pruning + graph (distance map given), the peers extraction only.", "",
             "## Worst and best mask of the corpus, per method and peer", "",
             "| skelstream method | peer | worst: mask | peer / skelstream | best: mask | peer / skelstream |", "|---|---|---|---|---|---|"]
    for (method, peer), rs in group(rows).items():
        lo, hi = min(rs, key=lambda r: r["speedup"]), max(rs, key=lambda r: r["speedup"])
        lines.append(f"| {method} | {peer} | {lo['mask']} {lo['resolution']} | {lo['speedup']:.1f}× | {hi['mask']} {hi['resolution']} | {hi['speedup']:.1f}× |")
    lines += ["", "## Every mask", "",
              "| mask | foreground | resolution | skelstream method | peer | skelstream µs | peer µs | peer / skelstream |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mask']} | {100 * r['foreground']:.0f} % | {r['resolution']} | {r['method']} | {r['peer']} | {r['skelstream_us']:.0f} | {r['peer_us']:.0f} | {r['speedup']:.1f}× |")
    with open(args.out + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
