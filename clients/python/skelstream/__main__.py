"""Quick checks of a running pipeline from the command line.

    python -m skelstream poses --pipeline NAME [--prefix P] [--count N]
    python -m skelstream top   --pipeline NAME [--prefix P]

``poses`` prints poses as JSON Lines; ``top`` prints each stage's latest
counters and latency (µs) once every stage has reported.
"""

import argparse
import json
import sys
from typing import List, Optional

from . import STAGES, connect


def _poses(args) -> int:
    client = connect(args.pipeline, args.prefix)
    n = 0
    for p in client.poses(timeout=args.timeout):
        print(json.dumps({"seq": p.seq, "status": p.status, "model": p.model, "params": p.params,
                          "residual_px": p.residual, "end_to_end_us": p.end_to_end_us}))
        n += 1
        if args.count and n >= args.count:
            return 0
    print(f"skelstream: no pose for {args.timeout} s from {args.pipeline!r}", file=sys.stderr)
    return 1


def _top(args) -> int:
    client = connect(args.pipeline, args.prefix)
    latest = {}
    for m in client.metrics(timeout=args.timeout):
        if m.stage < len(STAGES):
            latest[STAGES[m.stage]] = m
        if len(latest) == len(STAGES):
            print(f"{'stage':<10}{'pid':>8}{'published':>11}{'processed':>11}{'dropped':>9}"
                  f"{'errors':>8}{'p50 us':>9}{'p99 us':>9}")
            for s in STAGES:
                m = latest[s]
                print(f"{s:<10}{m.pid:>8}{m.published:>11}{m.processed:>11}{m.dropped:>9}"
                      f"{m.errors:>8}{m.compute.p50 / 1e3:>9.1f}{m.compute.p99 / 1e3:>9.1f}")
            return 0
    print(f"skelstream: not every stage of {args.pipeline!r} reported within {args.timeout} s",
          file=sys.stderr)
    return 1


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m skelstream", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    for name, help_ in (("poses", "print poses as JSON Lines"), ("top", "print each stage's counters once")):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--pipeline", default="skelstream", help="the pipeline's name")
        p.add_argument("--prefix", default="iox2_", help="its iceoryx2 resource prefix")
        p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for data")
        if name == "poses":
            p.add_argument("--count", type=int, default=0, help="stop after N poses (0: until the timeout)")
    args = ap.parse_args(argv)
    try:
        return _poses(args) if args.command == "poses" else _top(args)
    except KeyboardInterrupt:
        return 0
    except TimeoutError as e:
        print(f"skelstream: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
