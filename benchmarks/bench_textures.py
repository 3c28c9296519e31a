"""Texture baking of the default asset: what textures add to `woodgen generate`.

Simulates the default spec once (hinoki, 0.3 m x 1 m, 5 years, 24 Sections,
10,000 nodes), meshes it, then times, with the kernels compiled (a first call
outside the clock):
  * one 2048 bake of the last Section and its PNG encoding,
  * the animated asset's whole plan (24 Sections at 1024 + the last at 2048:
    woodgen.export.texturing.texture_plan) baked and written, threads as in export,
  * the default asset's files: aged_log.usd, its textures and a .glb.
Prints seconds and MB, and the target (baking the default asset's textures at 2048
under 5 s). Run:  .venv/bin/python benchmarks/bench_textures.py [--size 2048]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from woodgen import Spec, simulate
from woodgen.export import texturing
from woodgen.mesh.builder import build_meshes
from woodgen.appearance.textures import MAPS, bake, bake_sets


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=2048)
    args = ap.parse_args()
    spec = Spec(texture_size=args.size)
    t = time.perf_counter()
    result = simulate(spec)
    meshes = build_meshes(result, spec)
    print(f"simulate + mesh: {time.perf_counter() - t:.1f} s (not part of the figures below)")
    last = meshes.meshes[-1]
    bake(last, result, spec, 64)  # compile / load the kernels' cache
    t = time.perf_counter()
    ts = bake(last, result, spec, args.size)
    t_bake = time.perf_counter() - t
    t = time.perf_counter()
    sizes = {m: len(ts.png_bytes(m)) for m in MAPS}
    t_png = time.perf_counter() - t
    print(f"one {args.size} set: bake {t_bake:.2f} s, PNG {t_png:.2f} s, "
          + ", ".join(f"{m} {b / 1e6:.1f} MB" for m, b in sizes.items()))
    plan = texturing.texture_plan(len(meshes.meshes), range(len(meshes.meshes)), spec, static=False, atlas=True)
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        sets = bake_sets(result, meshes, spec, plan)
        t_plan = time.perf_counter() - t
        t = time.perf_counter()
        files = texturing.write_texture_sets(Path(d), "aged_log", sets, anim=set(sets))
        t_write = time.perf_counter() - t
        mb = sum(f.stat().st_size for f in files) / 1e6
        print(f"animated plan ({len(sets)} sets): bake {t_plan:.2f} s, write {t_write:.2f} s, "
              f"{len(files)} files, {mb:.1f} MB; target: under 5 s -> "
              f"{'met' if t_plan + t_write < 5 else 'NOT met'} ({t_plan + t_write:.2f} s)")
        from woodgen.export import gltf, usd

        t = time.perf_counter()
        out = usd.write(meshes, spec, Path(d) / "aged_log.usd", result=result)
        t_usd = time.perf_counter() - t
        usd_mb = out[0].stat().st_size / 1e6
        tex_mb = sum(p.stat().st_size for p in out[1:]) / 1e6
        t = time.perf_counter()
        gltf.write(meshes, spec, Path(d) / "aged_log.glb", result=result)
        t_glb = time.perf_counter() - t
        glb_mb = (Path(d) / "aged_log.glb").stat().st_size / 1e6
        print(f"default files: aged_log.usd {usd_mb:.1f} MB + textures {tex_mb:.1f} MB "
              f"({t_usd:.1f} s); aged_log.glb {glb_mb:.1f} MB ({t_glb:.1f} s)")


if __name__ == "__main__":
    main()
