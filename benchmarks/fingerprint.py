"""Fingerprint of woodgen's outputs, for restructurings that must not change them.

    python benchmarks/fingerprint.py OUT_DIR > fp.txt

Writes a small set of assets covering every format and layout (animated USD/GLB/USDZ,
stable topology, payload layout, age variants, glTF morph targets, static ages) into
OUT_DIR and prints one line per file: its SHA-256 and its path relative to OUT_DIR.
Two runs of the same code print the same lines; diff two outputs to compare codes.
"""
import hashlib
import pathlib
import subprocess
import sys

RUNS = {
    "anim": ["--nodes", "3000", "--sections", "6", "--texture-size", "256",
             "-o", "anim.usdc", "-o", "anim.glb", "-o", "anim.usdz"],
    "static": ["--nodes", "3000", "--sections", "6", "--texture-size", "256", "--age", "2",
               "-o", "static.usda", "-o", "static.glb"],
    "stable": ["--nodes", "3000", "--sections", "6", "--texture-size", "128",
               "--topology", "stable", "--gltf-mode", "morph", "--species", "white_oak",
               "--diameter", "0.45", "--years", "8", "--seed", "21",
               "-o", "stable.usda", "-o", "stable.glb"],
    "payload": ["--nodes", "3000", "--sections", "6", "--texture-size", "128",
                "--layout", "payload", "--age-variants", "1,3", "--species", "sugi",
                "-o", "payload.usda"],
}


def main(out: pathlib.Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for args in RUNS.values():
        subprocess.run([sys.executable, "-m", "woodgen_cli", "generate", "-q", *args],
                       cwd=out, check=True)
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        print(digest, path.relative_to(out))


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]))
