"""Fingerprints of three short runs: the sha256 of every frame and contact array of their trajectories.

A refactor that must keep the same bits (same arithmetic in the same order) is checked by
running this on the commit before and after it and comparing the printed digests::

    python bench/fingerprint.py --out /tmp/fp-new > new.json
    git worktree add /tmp/base BASE && (cd /tmp/base && python bench/fingerprint.py ...) > old.json

The cases (all from cases/demo/drum.toml, Table 2 material, seed 1):
  spheres  the demo drum, 160 exact spheres, 30 rpm, 0.4 s of rotation;
  concave  60 S_r 0.80 N10 bodies (500 nodes), 0.25 s of rotation: pairs with several patches
           and tangential history;
  mixed    80 spheres and 40 S_r 0.80 bodies, 0.25 s of rotation.
Each is run on 2 threads (the bits do not depend on the thread count; tests/lsdem/test_energy.py).
"""

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import h5py

REPO = Path(__file__).resolve().parents[1]
BASE = REPO / "cases" / "demo" / "drum.toml"
SR080 = str(REPO / "cases" / "shapes" / "sphericity" / "S0.80_N10.anm")

CASES = {
    "spheres": ["time.duration=0.4", "output.frame_interval=0.1"],
    "concave": [f'particles.0.shape="{SR080}"', "particles.0.count=60", "time.duration=0.25",
                "output.frame_interval=0.05"],
    "mixed": ["particles.0.count=80", "time.duration=0.25", "output.frame_interval=0.05"],
}
MIXED_SECOND = f"""
[[particles]]
shape = "{SR080}"
count = 40
equivalent_diameter = 0.004
"""


def digest(path):
    """{dataset name: sha256 of its bytes} for the frames and contacts of a trajectory."""
    out = {}
    with h5py.File(path, "r") as f:
        complete = int(f["frames"].attrs["complete"])
        for group in ("frames", "contacts"):
            for name, data in f[group].items():
                values = data[:complete] if group == "frames" else data[:]
                out[f"{group}/{name}"] = hashlib.sha256(values.tobytes()).hexdigest()[:16]
        out["frames"] = complete
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the runs (replaced)")
    parser.add_argument("--only", nargs="*", default=list(CASES), help="cases to run")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    result = {}
    for name in args.only:
        case = args.out / f"{name}.toml"
        text = BASE.read_text()
        if name == "mixed":
            text += MIXED_SECOND
        case.write_text(text)
        run_dir = args.out / name
        subprocess.run(["rm", "-rf", str(run_dir)], check=True)
        command = [str(Path(sys.executable).parent / "lsdem"), "run", str(case), "--out", str(run_dir), "--threads", "2"]
        for item in CASES[name]:
            command += ["--set", item]
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        result[name] = digest(run_dir / "trajectory.h5")
        print(name, "done", file=sys.stderr)
    print(json.dumps(result, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
