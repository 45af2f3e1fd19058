"""skelstream's distance maps against OpenCV and SciPy on the same masks.

Checks that the results agree (exactly for the exact methods, within float
tolerance for the Euclidean ones) and prints the speed ratios, measured side
by side in one run, single-threaded. Writes <out>.json and <out>.md.
"""

import argparse
import json
import os
import platform
import re
import subprocess
import tempfile
import time

import cv2
import numpy as np
import scipy
import scipy.ndimage as ndi

cv2.setNumThreads(1)


def median_us(fn, runs):
    fn()  # warm-up: first-call allocations and caches
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e6)


def skelstream(exe, mask_path, method, runs, out_npy):
    line = subprocess.run(
        [exe, "distmap", mask_path, "--method", method, "--repeat", str(runs), "-o", out_npy],
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(line)["median_us"], np.load(out_npy)


def corpus(folder, sizes=""):
    """(mask, WxH, path) of every corpus PNG `<mask>-<W>x<H>.png` in `folder`
    (written by the `masks` binary), by size then mask."""
    keep = set(s for s in sizes.split(",") if s)
    found = []
    for name in os.listdir(folder):
        m = re.fullmatch(r"(.+)-(\d+)x(\d+)\.png", name)
        if m and (not keep or f"{m[2]}x{m[3]}" in keep):
            found.append((int(m[2]) * int(m[3]), m[1], f"{m[2]}x{m[3]}", os.path.join(folder, name)))
    return [(mask, res, path) for _, mask, res, path in sorted(found)]


def group(rows):
    """Rows by (method, peer), in first-seen order."""
    out = {}
    for r in rows:
        out.setdefault((r["method"], r["peer"]), []).append(r)
    return out


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skelstream", required=True)
    ap.add_argument("--masks", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--sizes", default="", help="only these sizes, e.g. 640x480,1280x720")
    ap.add_argument("--methods", default="", help="only these methods, e.g. edt,cityblock")
    args = ap.parse_args()

    rows = []
    tmp = tempfile.mkdtemp()
    for mask_name, res, path in corpus(args.masks, args.sizes):
        m = (cv2.imread(path, cv2.IMREAD_GRAYSCALE) != 0).astype(np.uint8)
        h, w = m.shape
        out = os.path.join(tmp, "d.npy")
        src = np.ones((h, w), np.float32)
        dst = np.empty_like(src)
        memcpy = median_us(lambda: np.copyto(dst, src), args.runs)

        peers = {
            "edt": [
                ("opencv DIST_L2 MASK_PRECISE", lambda: cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE), 1e-4),
                ("scipy distance_transform_edt", lambda: ndi.distance_transform_edt(m), 1e-4),
            ],
            "chamfer-3-4": [
                # OpenCV's 3x3 L2 uses weights 0.955/1.3693, not 3-4: timed, not compared.
                ("opencv DIST_L2 3x3", lambda: cv2.distanceTransform(m, cv2.DIST_L2, 3), None),
                ("scipy distance_transform_cdt (no 3-4 mask)", None, None),
            ],
            "cityblock": [
                ("opencv DIST_L1", lambda: cv2.distanceTransform(m, cv2.DIST_L1, 3), 0.0),
                ("scipy distance_transform_cdt taxicab", lambda: ndi.distance_transform_cdt(m, metric="taxicab"), 0.0),
            ],
            "chessboard": [
                ("opencv DIST_C", lambda: cv2.distanceTransform(m, cv2.DIST_C, 3), 0.0),
                ("scipy distance_transform_cdt chessboard", lambda: ndi.distance_transform_cdt(m, metric="chessboard"), 0.0),
            ],
        }
        for method, contenders in peers.items():
            if args.methods and method not in args.methods.split(","):
                continue
            ours_us, ours = skelstream(args.skelstream, path, method, args.runs, out)
            for peer, fn, tol in contenders:
                if fn is None:
                    continue
                peer_us = median_us(fn, args.runs)
                agree = None
                if tol is not None:
                    theirs = fn().astype(np.float64)
                    err = float(np.max(np.abs(theirs - ours)))
                    agree = err <= tol * max(1.0, float(theirs.max()))
                rows.append({
                    "mask": mask_name, "foreground": float(m.mean()),
                    "resolution": res, "method": method, "peer": peer,
                    "skelstream_us": ours_us, "peer_us": peer_us,
                    "speedup": peer_us / ours_us, "agree": agree,
                    "memcpy_us": memcpy, "vs_memcpy": ours_us / memcpy,
                })

    report = {
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(),
                    "opencv": cv2.__version__, "scipy": scipy.__version__, "numpy": np.__version__},
        "date": time.strftime("%Y-%m-%d"),
        "note": "medians of one run on a possibly shared machine; compare the ratios, not the absolute times",
        "runs": args.runs,
        "rows": rows,
    }
    with open(args.out + ".json", "w") as f:
        json.dump(report, f, indent=2)
    lines = [
        f"# Distance maps against peers ({report['date']})",
        "",
        f"{report['machine']['cpu']}, {report['machine']['cores']} cores; OpenCV {cv2.__version__}, SciPy {scipy.__version__}; "
        f"single-threaded; median of {args.runs} runs each, one run on a possibly shared machine: read the ratios.",
        "",
        "## Worst and best mask of the corpus, per method and peer",
        "",
        "| skelstream method | peer | worst: mask | peer / skelstream | skelstream / memcpy | best: mask | peer / skelstream | skelstream / memcpy |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (method, peer), rs in group(rows).items():
        lo, hi = min(rs, key=lambda r: r["speedup"]), max(rs, key=lambda r: r["speedup"])
        lines.append(f"| {method} | {peer} | {lo['mask']} {lo['resolution']} | {lo['speedup']:.2f}× | {lo['vs_memcpy']:.1f}× | "
                     f"{hi['mask']} {hi['resolution']} | {hi['speedup']:.2f}× | {hi['vs_memcpy']:.1f}× |")
    lines += [
        "",
        "## Every mask",
        "",
        "| mask | foreground | resolution | skelstream method | peer | skelstream µs | peer µs | peer / skelstream | results agree | skelstream / memcpy of output |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        agree = {None: "not comparable", True: "yes", False: "**NO**"}[r["agree"]]
        lines.append(f"| {r['mask']} | {100 * r['foreground']:.0f} % | {r['resolution']} | {r['method']} | {r['peer']} | {r['skelstream_us']:.0f} | {r['peer_us']:.0f} | "
                     f"{r['speedup']:.2f}× | {agree} | {r['vs_memcpy']:.1f}× |")
    with open(args.out + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    if any(r["agree"] is False for r in rows):
        raise SystemExit("results disagree")


if __name__ == "__main__":
    main()
