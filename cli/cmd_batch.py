"""``woodgen batch FARM.toml -o DIR``: an asset farm on local processes or Dask.

A closed standard output (``woodgen batch ... --json | head -n 1``) stops the
printing, never the farm: every asset is still made, and the exit status is the
farm's (0, or 1 if an asset failed).
"""

from __future__ import annotations

import json
import os
import sys


class _Out:
    """Prints to standard output until the reader goes away, then drops the rest."""

    def __init__(self):
        self.closed = False

    def __call__(self, *args) -> None:
        if self.closed:
            return
        try:
            print(*args, flush=True)
        except (BrokenPipeError, ValueError):
            self.closed = True
            # later writes (and the flush at exit) go nowhere instead of failing
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def register(sub):
    p = sub.add_parser("batch", help="make many asset variants (local processes or Dask)")
    p.add_argument("farm", help="farm spec TOML (see samples/farm.toml)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--scheduler", default=None,
                   help="'local' (start a Dask LocalCluster) or tcp://HOST:PORT of a Dask scheduler")
    p.add_argument("--max-assets", type=int, default=None, metavar="N",
                   help="refuse a farm of more than N assets (default 10000); counted before "
                        "anything is expanded")
    p.add_argument("--asset-timeout", type=float, default=None, metavar="SECONDS",
                   help="stop an asset that makes no progress for this long, and fail it "
                        "(local workers; default: the farm's asset_timeout, else 1800)")
    p.add_argument("--dry-run", action="store_true", help="list what would be made")
    p.add_argument("--json", action="store_true",
                   help="one JSON line per asset (a closed pipe stops the printing, not the farm)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args) -> int:
    from woodgen.farm import load_farm, run_batch  # here, not at the top: `woodgen --help` stays light
    from woodgen.farm.task import asset_is_complete, check_names, task_hash
    from pathlib import Path

    from woodgen.errors import WoodgenError

    if args.workers is not None and args.workers < 1:
        raise WoodgenError(f"--workers must be >= 1, got {args.workers}")
    from woodgen.farm.farmfile import MAX_ASSETS

    if args.max_assets is not None and args.max_assets < 1:
        raise WoodgenError(f"--max-assets must be >= 1, got {args.max_assets}")
    farm = load_farm(args.farm, max_assets=args.max_assets or MAX_ASSETS)
    tasks = farm["tasks"]
    out = Path(args.output)
    check_names(tasks, out)
    if args.dry_run:
        for t in tasks:
            state = "skip" if asset_is_complete(out / t["name"], task_hash(t)) else "make"
            s = t["spec"]
            if args.json:
                print(json.dumps({"name": t["name"], "action": state, "spec": s, "formats": t["formats"]}))
            else:
                print(f"{state}  {t['name']}  {s['species']} d={s['diameter']:g} m "
                      f"L={s['length']:g} m {s['years']:g} y seed={s['seed']} "
                      f"-> {', '.join(t['formats'])}")
        if not args.json:
            print(f"{len(tasks)} assets")
        return 0

    out_line = _Out()

    def report(r):
        if args.json:
            out_line(json.dumps(r, sort_keys=True))
        elif not args.quiet:
            msg = r["error"] if r["status"] == "failed" else f"{r['seconds']:.1f} s"
            out_line(f"{r['status']:<8} {r['name']}  {msg}")

    from woodgen.farm.batch import FROM_FARM

    timeout = FROM_FARM if args.asset_timeout is None else args.asset_timeout
    results = run_batch(farm, out, workers=args.workers, scheduler=args.scheduler, on_result=report,
                        asset_timeout=timeout)
    failed = [r for r in results if r["status"] == "failed"]
    if not args.quiet and not args.json:
        made = sum(r["status"] == "made" for r in results)
        skipped = sum(r["status"] == "skipped" for r in results)
        out_line(f"\n{'asset':<40} {'status':<8} {'seconds':>8}")
        for r in results:
            out_line(f"{r['name']:<40} {r['status']:<8} {r['seconds']:>8.1f}")
        out_line(f"{made} made, {skipped} skipped, {len(failed)} failed")
    for r in failed:
        print(f"woodgen: asset {r['name']} failed: {r['error']}", file=sys.stderr)
    return 1 if failed else 0
