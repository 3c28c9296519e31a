"""``woodgen validate FILE...``: check written assets.

USD files go through every ``pxr.UsdValidation`` validator, NVIDIA's Omniverse
Asset Validator (when ``omniverse-asset-validator`` is installed, or
``--omniverse``) and woodgen's own per-time-sample mesh checks; glTF files
through the Khronos glTF-Validator (see :mod:`woodgen.tools.validate`). Every
error and warning the validators give is printed. Exit status: 0 no problems
(warnings allowed), 1 problems found (or a file that could not be validated),
2 a missing or unreadable file.
"""

from __future__ import annotations

import argparse
import json


def register(sub):
    p = sub.add_parser("validate", help="validate USD / glTF files woodgen wrote",
                       description="Run every pxr.UsdValidation validator, the Omniverse Asset "
                                   "Validator (when installed) and woodgen's own per-time-sample "
                                   "mesh checks (USD), or the Khronos glTF-Validator (glTF). "
                                   "Prints every error and warning; exit 1 when there are errors.")
    p.add_argument("files", nargs="+", metavar="FILE", help="asset file(s) to check")
    p.add_argument("--omniverse", action=argparse.BooleanOptionalAction, default=None,
                   help="run NVIDIA's Omniverse Asset Validator on USD files (default: when "
                        "omniverse-asset-validator is installed)")
    p.add_argument("--json", action="store_true", help="machine-readable JSON report")
    p.set_defaults(func=run)


def run(args) -> int:
    # here, not at the top: `woodgen --help` stays light
    from woodgen.tools.validate import check_file, omniverse_available

    omniverse = omniverse_available() if args.omniverse is None else args.omniverse
    # Every file is checked before reporting; a missing file raises WoodgenError
    # (exit 2) before anything is printed, so the report is never half a list.
    report = {f: check_file(f, omniverse=omniverse) for f in args.files}
    if args.json:
        print(json.dumps([{"file": f, "valid": not r.problems, "problems": r.problems,
                           "warnings": r.warnings} for f, r in report.items()], indent=2))
    else:
        for f, r in report.items():
            if not r.problems and not r.warnings:
                print(f"{f}: OK")
                continue
            n, w = len(r.problems), len(r.warnings)
            print(f"{f}: {n} problem{'s' if n != 1 else ''}, {w} warning{'s' if w != 1 else ''}")
            for msg in r.problems:
                print(f"  - {msg}")
            for msg in r.warnings:
                print(f"  - warning: {msg}")
    return 1 if any(r.problems for r in report.values()) else 0
