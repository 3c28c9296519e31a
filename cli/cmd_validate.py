"""``woodgen validate FILE...``: check written assets.

USD files go through every ``pxr.UsdValidation`` validator and woodgen's own
per-time-sample mesh checks; glTF files through the Khronos glTF-Validator (see
:mod:`woodgen.tools.validate`). Exit status: 0 all files clean, 1 problems found (or a
file that could not be validated), 2 a missing or unreadable file.
"""

from __future__ import annotations

import json


def register(sub):
    p = sub.add_parser("validate", help="validate USD / glTF files woodgen wrote",
                       description="Run every pxr.UsdValidation validator and woodgen's own "
                                   "per-time-sample mesh checks (USD), or the Khronos "
                                   "glTF-Validator (glTF). Exit 1 when anything fails.")
    p.add_argument("files", nargs="+", metavar="FILE", help="asset file(s) to check")
    p.add_argument("--json", action="store_true", help="machine-readable JSON report")
    p.set_defaults(func=run)


def run(args) -> int:
    from woodgen.tools.validate import validate_file  # here, not at the top: `woodgen --help` stays light
    # Every file is checked before reporting; a missing file raises WoodgenError
    # (exit 2) before anything is printed, so the report is never half a list.
    report = {f: validate_file(f) for f in args.files}
    if args.json:
        print(json.dumps([{"file": f, "valid": not p, "problems": p} for f, p in report.items()],
                         indent=2))
    else:
        for f, problems in report.items():
            if not problems:
                print(f"{f}: OK")
                continue
            print(f"{f}: {len(problems)} problem{'s' if len(problems) != 1 else ''}")
            for msg in problems:
                print(f"  - {msg}")
    return 1 if any(report.values()) else 0
