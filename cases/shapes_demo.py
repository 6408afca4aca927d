"""The main job until the drum solver lands: convert every shipped shape.

For each A_nm file under cases/shapes/ this builds the particle template
(4 mm equivalent diameter, 30 cells per diameter, 1000 surface nodes), writes
it with STL/VTP meshes and the level set (ParaView opens the .vtp/.vti files),
renders the Fig. 4/5-style picture, and writes a summary table.

Usage: python cases/shapes_demo.py [--out out/shapes]
"""

import argparse
import csv
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/shapes")
    args = parser.parse_args(argv)
    from shtools import cli

    out = Path(args.out)
    files = sorted((ROOT / "cases" / "shapes").glob("*/*.anm"))
    if not files:
        print(f"no shapes found under {ROOT / 'cases' / 'shapes'}", file=sys.stderr)
        return 2
    rows = []
    for index, path in enumerate(files, start=1):
        family = path.parent.name
        folder = out / family
        start = time.perf_counter()
        status = cli.main(["convert", str(path), "--out", str(folder), "--diameter", "0.004",
                           "--formats", "h5,stl,vtp"])
        if status == 0:
            status = cli.main(["render", str(folder / f"{path.stem}.h5"), "--out", str(folder / f"{path.stem}.png")])
        if status != 0:
            return status
        from shtools.template import load

        template = load(folder / f"{path.stem}.h5")
        rows.append({"family": family, "shape": path.stem, "degree": template.degree,
                     "sphericity": round(template.sphericity, 6),
                     "equivalent_diameter_m": template.equivalent_diameter,
                     "grid": "x".join(map(str, template.grid.shape)), "nodes": len(template.nodes),
                     "seconds": round(time.perf_counter() - start, 2)})
        print(f"[{index}/{len(files)}] {family}/{path.stem} done in {rows[-1]['seconds']} s", flush=True)
    table = out / "summary.csv"
    with open(table, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {table} and {len(rows)} templates, meshes and pictures under {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
