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


def scaling_svg(rows):
    """Log-log scatter of skelstream's time against the foreground's pixel
    count, one colour per mask (its three sizes), beside scikit-image's
    skeletonize (hollow), with a line of slope 1 (time proportional to the
    foreground) through skelstream's median time per pixel."""
    import math
    pts = {}
    for r in rows:
        if r["peer"] == "skimage skeletonize":
            pts.setdefault(r["mask"], []).append((r["foreground_px"], r["skelstream_us"], r["peer_us"]))
    W, H, L, B = 640, 420, 70, 50
    xs = [p[0] for v in pts.values() for p in v]
    ys = [y for v in pts.values() for p in v for y in p[1:]]
    x0, x1 = math.log10(min(xs)) - 0.1, math.log10(max(xs)) + 0.1
    y0, y1 = math.log10(min(ys)) - 0.1, math.log10(max(ys)) + 0.1
    X = lambda v: L + (math.log10(v) - x0) / (x1 - x0) * (W - L - 150)
    Y = lambda v: H - B - (math.log10(v) - y0) / (y1 - y0) * (H - B - 20)
    colours = ["#4c78a8", "#f58518", "#54a24b", "#e45756", "#72b7b2", "#b279a2", "#9d755d", "#eeca3b"]
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="11">',
           f'<text x="{L}" y="14">skeleton + pruning + graph, µs, against foreground pixels (log-log); hollow: scikit-image skeletonize</text>',
           f'<line x1="{L}" y1="{H - B}" x2="{W - 150}" y2="{H - B}" stroke="black"/>',
           f'<line x1="{L}" y1="{H - B}" x2="{L}" y2="20" stroke="black"/>']
    for e in range(math.ceil(x0), math.floor(x1) + 1):
        out.append(f'<text x="{X(10 ** e):.0f}" y="{H - B + 15}" text-anchor="middle">1e{e}</text>')
    for e in range(math.ceil(y0), math.floor(y1) + 1):
        out.append(f'<text x="{L - 5}" y="{Y(10 ** e) + 4:.0f}" text-anchor="end">1e{e}</text>')
    per_px = sorted(p[1] / p[0] for v in pts.values() for p in v)[len(xs) // 2]
    lo, hi = min(xs), max(xs)
    out.append(f'<line x1="{X(lo):.1f}" y1="{Y(lo * per_px):.1f}" x2="{X(hi):.1f}" y2="{Y(hi * per_px):.1f}" stroke="#999" stroke-dasharray="4"/>')
    for k, (mask, v) in enumerate(sorted(pts.items())):
        c = colours[k % len(colours)]
        for fx, ours, theirs in v:
            out.append(f'<circle cx="{X(fx):.1f}" cy="{Y(ours):.1f}" r="4" fill="{c}"><title>{mask} {fx} px: {ours:.0f} µs</title></circle>')
            out.append(f'<circle cx="{X(fx):.1f}" cy="{Y(theirs):.1f}" r="4" fill="none" stroke="{c}"><title>{mask} {fx} px: skimage {theirs:.0f} µs</title></circle>')
        out.append(f'<circle cx="{W - 140}" cy="{30 + 16 * k}" r="4" fill="{c}"/><text x="{W - 130}" y="{34 + 16 * k}">{mask}</text>')
    out.append(f'<text x="{W - 140}" y="{34 + 16 * (len(pts) + 1)}">dashed: slope 1</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skelstream", required=True)
    ap.add_argument("--masks", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--sizes", default="", help="only these sizes, e.g. 640x480,1280x720")
    ap.add_argument("--methods", default="medial,zhang-suen,guo-hall")
    ap.add_argument("--rounds", type=int, default=1,
                    help="alternate skelstream and each peer this many times per mask and keep each one's lowest "
                         "median: on a VM whose speed drifts, both then see the same spells")
    ap.add_argument("--cpu", type=int, default=None,
                    help="pin this script, its peers and the skelstream processes it starts (they inherit it) to this CPU")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    rows = []
    for mask_name, res, path in corpus(args.masks, args.sizes):
        m = cv2.imread(path, cv2.IMREAD_GRAYSCALE) != 0
        h, w = m.shape
        for method in args.methods.split(","):
            def ours_us():
                line = subprocess.run([args.skelstream, "skeleton", path, "--method", method, "--repeat", str(args.runs)],
                                      check=True, capture_output=True, text=True).stdout
                return json.loads(line)["median_us"]
            peers = [("skimage skeletonize", lambda: skeletonize(m))]
            if method == "medial":
                peers.append(("skimage medial_axis", lambda: medial_axis(m)))
            if method == "zhang-suen":
                u8 = m.astype(np.uint8) * 255
                peers.append(("opencv ximgproc thinning ZHANGSUEN", lambda: cv2.ximgproc.thinning(u8, thinningType=cv2.ximgproc.THINNING_ZHANGSUEN)))
            if method == "guo-hall":
                u8 = m.astype(np.uint8) * 255
                peers.append(("opencv ximgproc thinning GUOHALL", lambda: cv2.ximgproc.thinning(u8, thinningType=cv2.ximgproc.THINNING_GUOHALL)))
            best = [float("inf")] * (1 + len(peers))
            for _ in range(max(1, args.rounds)):
                best[0] = min(best[0], ours_us())
                for k, (_, fn) in enumerate(peers):
                    best[1 + k] = min(best[1 + k], median_us(fn, args.runs))
            ours = best[0]
            for (peer, _), theirs in zip(peers, best[1:]):
                rows.append({"mask": mask_name, "foreground": float(m.mean()), "foreground_px": int(m.sum()), "resolution": res,
                             "method": method, "peer": peer,
                             "skelstream_us": ours, "peer_us": theirs, "speedup": theirs / ours})
    date = time.strftime("%Y-%m-%d")
    report = {"machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "skimage": skimage.__version__, "opencv": cv2.__version__},
              "date": date, "runs": args.runs, "rounds": args.rounds, "cpu": args.cpu,
              "note": "medians of one run on a possibly shared machine; compare the ratios", "rows": rows}
    with open(args.out + ".json", "w") as f:
        json.dump(report, f, indent=2)
    lines = [f"# Skeletons against peers ({date})", "",
             f"{report['machine']['cpu']}, {os.cpu_count()} cores; scikit-image {skimage.__version__}, OpenCV {cv2.__version__}; "
             f"median of {args.runs} runs, the lowest of {args.rounds} alternated rounds; skelstream = extraction + pruning + graph (distance map given), the peers extraction only.", "",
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
    with open(args.out + ".svg", "w") as f:
        f.write(scaling_svg(rows))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
