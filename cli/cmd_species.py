"""``woodgen species``: list the bundled species presets."""

from __future__ import annotations

import json

from woodgen.species import load_species, species_keys

COLUMNS = [  # (header, summary key, format)
    ("key", "key", "{}"), ("species", "latin", "{}"),
    ("R %", "shrinkage_radial_pct", "{:.2f}"), ("T %", "shrinkage_tangential_pct", "{:.2f}"),
    ("FSP %", "fsp_pct", "{:.0f}"), ("density", "basic_density_kg_m3", "{:.0f}"),
    ("E_L GPa", "e_longitudinal_gpa", "{:.1f}"), ("ft90 MPa", "tensile_perp_mpa", "{:.1f}"),
    ("Gf J/m2", "fracture_energy_j_m2", "{:.0f}"),
    ("ring mm", "ring_width_mm", "{:.1f}"), ("D m2/s", "diffusivity_m2_s", "{:.1e}"),
]


def register(sub):
    p = sub.add_parser("species", help="list species presets")
    p.add_argument("--json", action="store_true", help="machine-readable JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    rows = [load_species(k).summary() for k in species_keys()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    cells = [[h for h, _, _ in COLUMNS]] + [[f.format(r[k]) for _, k, f in COLUMNS] for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
    for n, row in enumerate(cells):
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
        if n == 0:
            print("  ".join("-" * w for w in widths))
    return 0
