"""The ``shtools`` command: shape information, conversion, generation and pictures.

Errors in the input exit with status 2 and one line naming the file, line or
option; never a traceback.
"""

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import __version__
from .errors import ShapeError, ShapeFileError

MESH_FORMATS = ("stl", "ply", "obj", "vtp")
ALL_FORMATS = MESH_FORMATS + ("h5",)


class UsageError(ValueError):
    """A bad combination of command-line options."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad option in one line (no usage block), status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _integer_at_least(lowest, highest=None):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lowest or (highest is not None and value > highest):
            bounds = f">= {lowest}" if highest is None else f"between {lowest} and {highest}"
            raise argparse.ArgumentTypeError(f"expected an integer {bounds}, got {text!r}")
        return value

    return parse


def _degree(text):
    from .io import MAX_DEGREE

    return _integer_at_least(0, MAX_DEGREE)(text)


_non_negative_int = _integer_at_least(0)
_positive_int = _integer_at_least(1)


def _check_output_file(path):
    """Fail before any work if ``path`` cannot be written as a file."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"--out {path} is a folder; give a file name")
    if not path.parent.is_dir():
        raise UsageError(f"--out {path}: folder {path.parent} does not exist")


def _levels(text):
    try:
        levels = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not levels or any(not 0 <= v <= 8 for v in levels):
        raise argparse.ArgumentTypeError(f"levels must be between 0 and 8, got {text!r}")
    return levels


def _load(path, unit, degree=None):
    """Shape (or template) from a file; --degree truncates SH shapes and fits analytic ones."""
    from .io import load_shape
    from .shape import Ellipsoid
    from .template import load as load_template

    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        if unit != 1.0 or degree is not None:
            raise UsageError("--unit and --degree do not apply to a saved template")
        return load_template(path)
    shape = load_shape(path, unit)
    if degree is not None:
        if isinstance(shape, Ellipsoid):
            shape, _ = shape.to_sh(degree)
        elif degree > shape.degree:
            raise UsageError(f"--degree {degree} exceeds the degree {shape.degree} stored in {path}")
        else:
            shape = shape.truncated(degree)
    return shape


def cmd_info(args):
    from .massprops import quadrature_properties
    from .template import ParticleTemplate

    item = _load(args.file, args.unit, args.degree)
    if isinstance(item, ParticleTemplate):
        shape = item.shape
        props = quadrature_properties(shape)
        extra = {"template": item.summary()}
    else:
        shape = item
        shape.check_star_shaped()
        props = quadrature_properties(shape)
        extra = {}
    record = {
        "name": shape.name,
        "degree": shape.degree,
        "volume": props.volume,
        "surface_area": props.surface_area,
        "sphericity": props.sphericity,
        "equivalent_diameter": props.equivalent_diameter,
        "principal_moments": props.principal_moments.tolist(),
        "bounding_radius": props.bounding_radius,
        "centroid": props.centroid.tolist(),
        "star_shaped": True,
        **extra,
    }
    if args.mesh_levels:
        from .massprops import mesh_convergence

        record["mesh_convergence"] = mesh_convergence(shape, args.mesh_levels, reference=props)
    if args.json:
        print(json.dumps(record))
        return
    degree = "analytic" if shape.degree is None else str(shape.degree)
    rows = [
        ("shape", shape.describe()),
        ("degree", degree),
        ("volume", f"{props.volume:.6e} m^3"),
        ("surface area", f"{props.surface_area:.6e} m^2"),
        ("sphericity", f"{props.sphericity:.6f}"),
        ("equivalent diameter", f"{props.equivalent_diameter:.6e} m"),
        ("principal moments", " ".join(f"{v:.6e}" for v in props.principal_moments) + " m^5 (per unit density)"),
        ("bounding radius", f"{props.bounding_radius:.6e} m"),
        ("centroid offset", " ".join(f"{v:.3e}" for v in props.centroid) + " m"),
        ("star-shaped", "yes"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    if args.mesh_levels:
        print("\nmesh against quadrature (relative error: volume, area, principal moments)")
        print(f"{'level':>5} {'vertices':>9} {'volume':>11} {'area':>11} {'inertia':>11}")
        for row in record["mesh_convergence"]:
            print(f"{row['level']:>5} {row['vertices']:>9} {row['volume_error']:>11.3e} "
                  f"{row['area_error']:>11.3e} {row['inertia_error']:>11.3e}")


def _formats(text):
    formats = [f.strip().lower() for f in text.split(",") if f.strip()]
    unknown = [f for f in formats if f not in ALL_FORMATS]
    if unknown or not formats:
        raise UsageError(f"--formats: unknown format {unknown[0] if unknown else text!r} "
                         f"(choose from {','.join(ALL_FORMATS)})")
    return formats


def cmd_convert(args):
    from . import mesh as meshes, template as templates
    from .render import levelset_image, node_cloud
    from .template import ParticleTemplate

    formats = _formats(args.formats)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    item = _load(args.file, args.unit, args.degree)
    if isinstance(item, ParticleTemplate):
        raise UsageError(f"{args.file} is already a template; convert takes an A_nm file or a shape spec")
    template = templates.build_template(
        item, name=Path(args.file).stem, source=str(args.file), diameter=args.diameter,
        mesh_level=args.mesh_level, spacing=args.spacing,
        cells_per_diameter=args.cells_per_diameter, node_count=args.nodes)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    # Everything is written into a staging folder beside the outputs and moved into
    # place at the end: a failure (a full disk) leaves --out as it was.
    staging = Path(tempfile.mkdtemp(dir=out, prefix=f".{template.name}.staging."))
    current = [None]

    def named(suffix):  # not Path.with_suffix: shape names such as N05_S0.85 contain dots
        current[0] = out / f"{template.name}.{suffix}"
        return staging / f"{template.name}.{suffix}"

    try:
        if "h5" in formats:
            templates.save(template, named("h5"))
        mesh = template.mesh()
        for fmt in MESH_FORMATS:
            if fmt in formats:
                meshes.export(mesh, named(fmt))
        if "vtp" in formats:  # ParaView also gets the nodes and the level set
            for data, name in ((node_cloud(template), f"{template.name}_nodes.vtp"),
                               (levelset_image(template.grid), f"{template.name}_levelset.vti")):
                current[0] = out / name
                data.save(staging / name)
        from .atomic import write_json

        write_json(named("json"), template.summary(), indent=2)
        written = []
        for path in sorted(staging.iterdir()):
            current[0] = out / path.name
            os.replace(path, out / path.name)
            written.append(out / path.name)
    except OSError as error:
        raise UsageError(f"{current[0]}: cannot write: {error.strerror or error}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not any(out.iterdir()):
            out.rmdir()
    print(f"{template.name}: volume {template.volume:.4e} m^3, sphericity {template.sphericity:.4f}, "
          f"grid {'x'.join(map(str, template.grid.shape))} at {template.grid.spacing:.3e} m, "
          f"{len(template.nodes)} nodes")
    for path in written:
        print(f"  wrote {path}")


def cmd_generate(args):
    from . import families
    from .io import write_anm
    from .massprops import quadrature_properties
    from .shape import Ellipsoid

    if args.file is not None:
        return _generate_from(args)
    if args.truncate is not None:
        raise UsageError("--truncate N applies to --from FILE only")
    if args.unit is not None:
        raise UsageError("--unit applies to --from FILE only")
    if (args.sphericity is None) == (args.ellipsoid is None):
        raise UsageError("give exactly one of --sphericity S or --ellipsoid A B C (or --from FILE)")
    if args.degree is None:
        raise UsageError("--degree N is required with --sphericity or --ellipsoid")
    _check_output_file(args.out)
    if args.ellipsoid is not None:
        if args.seed is not None:
            raise UsageError("--seed applies to --sphericity only")
        a, b, c = args.ellipsoid
        shape, residual = Ellipsoid(a, b, c).to_sh(args.degree)
        comment = (f"shtools generate --ellipsoid {a!r} {b!r} {c!r} --degree {args.degree}\n"
                   f"least-squares fit residual: rms {residual['rms']:.3e} m, max {residual['max']:.3e} m "
                   f"(relative rms {residual['relative_rms']:.3e})\nunits: metres")
    else:
        seed = 0 if args.seed is None else args.seed
        shape, info = families.generate(args.sphericity, args.degree, seed, diameter=args.diameter)
        comment = (f"shtools generate --sphericity {args.sphericity!r} --degree {args.degree} --seed {seed} "
                   f"--diameter {args.diameter!r}\nunits: metres")
    props = quadrature_properties(shape)
    comment += f"\nsphericity {props.sphericity:.6f}, volume {props.volume:.6e} m^3"
    write_anm(args.out, shape, comment)
    print(f"{args.out}: degree {shape.degree}, sphericity {props.sphericity:.6f}, "
          f"equivalent diameter {props.equivalent_diameter:.6e} m")


DEFAULT_FROM_DEGREE = 10  # the degree of the paper's sphericity family (Fig. 4)


def _generate_from(args):
    """``generate --from FILE``: a member of the sphericity (Fig. 4) or degree (Fig. 5) series of a
    real particle (shtools.families.scaled_to_sphericity / truncated), written atomically."""
    from . import families
    from .io import write_anm
    from .massprops import quadrature_properties
    from .shape import SHShape

    for given, option in ((args.ellipsoid, "--ellipsoid"), (args.seed, "--seed")):
        if given is not None:
            raise UsageError(f"{option} does not apply to --from FILE")
    if (args.sphericity is None) == (args.truncate is None):
        raise UsageError("--from FILE takes exactly one of --sphericity S or --truncate N")
    if args.truncate is not None and args.degree is not None:
        raise UsageError("--degree applies to --sphericity; --truncate N sets the degree itself")
    _check_output_file(args.out)
    unit = 1.0 if args.unit is None else args.unit
    if Path(args.file).suffix.lower() in (".h5", ".hdf5"):
        raise UsageError(f"--from {args.file}: give an A_nm file, not a saved template")
    parent = _load(args.file, unit)
    if not isinstance(parent, SHShape):
        raise UsageError(f"--from {args.file}: needs spherical-harmonic coefficients (an A_nm file), "
                         f"got {parent.describe()}")
    # the library's messages start with the shape's name: the path, as the user gave it
    parent = SHShape(parent.coeffs, str(args.file))
    name = Path(args.out).stem  # not with_suffix: names such as S0.80_N10 contain dots
    if args.truncate is not None:
        coeffs = families.truncated(parent, args.truncate, diameter=args.diameter)
        how = (f"--truncate {args.truncate}: the first {args.truncate} degrees of {args.file} as they are, "
               "scaled to the diameter")
    else:
        degree = DEFAULT_FROM_DEGREE if args.degree is None else args.degree
        coeffs, factor = families.scaled_to_sphericity(parent, args.sphericity, degree, diameter=args.diameter)
        how = (f"--sphericity {args.sphericity!r} --degree {degree}: {args.file} cut at N = {degree}, "
               f"its n >= 1 terms times k = {factor!r}, scaled to the diameter")
    shape = SHShape(coeffs, name)
    props = quadrature_properties(shape)
    comment = (f"shtools generate --from {args.file} --unit {unit!r} --diameter {args.diameter!r}\n{how}\n"
               f"sphericity {props.sphericity:.6f}, volume {props.volume:.6e} m^3\nunits: metres")
    write_anm(args.out, shape, comment)
    print(f"{args.out}: degree {shape.degree}, sphericity {props.sphericity:.6f}, "
          f"equivalent diameter {props.equivalent_diameter:.6e} m")


def cmd_render(args):
    from . import template as templates
    from .render import render_template
    from .template import ParticleTemplate

    _check_output_file(args.out)
    item = _load(args.file, args.unit, args.degree)
    if not isinstance(item, ParticleTemplate):
        item = templates.build_template(item, name=Path(args.file).stem, source=str(args.file),
                                        diameter=args.diameter, node_count=args.nodes,
                                        cells_per_diameter=args.cells_per_diameter)
    render_template(item, args.out)
    print(f"wrote {args.out}")


def cmd_clump(args):
    from . import multisphere
    from .atomic import write_json

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    item = _load(args.file, args.unit, args.degree)
    stem = Path(args.file).stem  # not with_suffix: names such as S0.80_N10 contain dots
    body = multisphere.as_body(item, diameter=args.diameter, name=stem)
    clump = multisphere.fit_clump(body, args.spheres, method=args.method, resolution=args.resolution,
                                  seed=args.seed, mass_correction=args.mass_correction)
    out.mkdir(parents=True, exist_ok=True)
    paths = {suffix: out / f"{stem}_clump.{suffix}" for suffix in ("xyzr", "json", "png")}
    multisphere.write_clump(paths["xyzr"], clump)
    write_json(paths["json"], clump.report, indent=2)
    if not args.no_picture:
        multisphere.render_clump(body, clump, paths["png"])
    else:
        del paths["png"]
    report = clump.report
    correction = (f"density x {clump.density_scale:.4f}" if clump.mass_correction == "density"
                  else f"radii x {clump.radius_scale:.4f}")
    print(f"{stem}: {clump.count} spheres ({args.method}), volume error {report['volume_error']:+.4f}, "
          f"Dice {report['dice']:.4f}, surface deviation mean {report['surface_deviation_mean']:.4f} "
          f"max {report['surface_deviation_max']:.4f} D, mass corrected by {correction}")
    for path in paths.values():
        print(f"  wrote {path}")


def build_parser():
    parser = OneLineParser(prog="shtools", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"shtools {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    def shape_options(p):
        p.add_argument("file", help="A_nm file, analytic spec (.toml/.json) or template (.h5)")
        p.add_argument("--degree", type=_degree, help="truncate (or fit) the expansion at degree N")
        p.add_argument("--unit", type=_positive_float, default=1.0,
                       help="metres per file unit, e.g. 1e-5 for 0.01 mm voxels (default 1)")

    info = sub.add_parser("info", help="geometry and mass properties of a shape")
    shape_options(info)
    info.add_argument("--json", action="store_true", help="print one JSON object (SI units)")
    info.add_argument("--mesh-levels", type=_levels, default=None, metavar="L1,L2,...",
                      help="also report how radial meshes of these icosphere levels converge "
                           "to the quadrature values (e.g. 2,3,4,5,6)")
    info.set_defaults(run=cmd_info)

    convert = sub.add_parser("convert", help="build the particle template and meshes")
    shape_options(convert)
    convert.add_argument("--out", required=True, help="output folder")
    convert.add_argument("--diameter", type=_positive_float, help="scale to this equivalent diameter (m)")
    convert.add_argument("--mesh-level", type=_integer_at_least(0, 8), default=5,
                         help="icosphere subdivisions, 0 to 8 (default 5)")
    spacing = convert.add_mutually_exclusive_group()
    spacing.add_argument("--spacing", type=_positive_float, help="level-set grid spacing d0 (m)")
    spacing.add_argument("--cells-per-diameter", type=_positive_float, default=30.0,
                         help="grid cells across the equivalent diameter (default 30)")
    convert.add_argument("--nodes", type=_positive_int, default=1000, help="surface nodes (default 1000)")
    convert.add_argument("--formats", default=",".join(ALL_FORMATS),
                         help=f"comma-separated subset of {','.join(ALL_FORMATS)} (default all)")
    convert.set_defaults(run=cmd_convert)

    generate = sub.add_parser("generate", help="write an A_nm file of a generated shape")
    generate.add_argument("--sphericity", type=_positive_float, help="target sphericity (0 < S <= 1)")
    generate.add_argument("--ellipsoid", type=_positive_float, nargs=3, metavar=("A", "B", "C"),
                          help="semi-axes (m) of an ellipsoid to fit")
    generate.add_argument("--from", dest="file", metavar="FILE",
                          help="A_nm file of a real particle to derive the shape from: with --sphericity S "
                               "its n >= 1 terms are scaled by one factor, with --truncate N it is cut at N")
    generate.add_argument("--truncate", type=_degree, metavar="N",
                          help="with --from: keep degrees 0..N of the file as they are")
    generate.add_argument("--unit", type=_positive_float,
                          help="with --from: metres per file unit, e.g. 1e-5 for 0.01 mm voxels (default 1)")
    generate.add_argument("--degree", type=_degree,
                          help=f"maximum degree N (required, except with --from: default {DEFAULT_FROM_DEGREE})")
    generate.add_argument("--seed", type=_non_negative_int, help="random seed (default 0)")
    generate.add_argument("--diameter", type=_positive_float, default=0.004,
                          help="equivalent diameter (m) of a generated shape (default 0.004)")
    generate.add_argument("-o", "--out", required=True, help="output A_nm file")
    generate.set_defaults(run=cmd_generate)

    render = sub.add_parser("render", help="PNG of a shape, its surface nodes and a level-set slice")
    shape_options(render)
    render.add_argument("--out", required=True, help="output PNG")
    render.add_argument("--diameter", type=_positive_float, help="scale to this equivalent diameter (m)")
    render.add_argument("--nodes", type=_positive_int, default=1000, help="surface nodes (default 1000)")
    render.add_argument("--cells-per-diameter", type=_positive_float, default=30.0)
    render.set_defaults(run=cmd_render)

    clump = sub.add_parser("clump", help="fit a clump of K spheres (multisphere) to a shape")
    shape_options(clump)
    clump.add_argument("--spheres", type=_positive_int, required=True, metavar="K", help="number of spheres")
    clump.add_argument("--method", choices=("edt", "surface"), default="edt",
                       help="edt: medial balls of the voxelised body; surface: Ferellec-McDowell "
                            "tangent spheres (default edt)")
    clump.add_argument("--out", required=True, help="output folder (gets STEM_clump.xyzr, .json and .png)")
    clump.add_argument("--diameter", type=_positive_float, help="scale to this equivalent diameter (m)")
    clump.add_argument("--resolution", type=_integer_at_least(8, 512), default=64,
                       help="voxels along the longest side of the body (default 64)")
    clump.add_argument("--mass-correction", choices=("density", "radii"), default="density",
                       help="match the particle's mass by scaling the density or the radii (default density)")
    clump.add_argument("--seed", type=_non_negative_int, default=0, help="random seed (default 0)")
    clump.add_argument("--no-picture", action="store_true", help="skip the PNG")
    clump.set_defaults(run=cmd_clump)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except (ShapeFileError, UsageError) as error:
        print(f"shtools {args.command}: error: {error}", file=sys.stderr)
        return 2
    except (ShapeError, ValueError) as error:
        # problems found in the shape or the requested build: name the input file
        where = f"{args.file}: " if getattr(args, "file", None) and str(args.file) not in str(error) else ""
        print(f"shtools {args.command}: error: {where}{error}", file=sys.stderr)
        return 2
    except OSError as error:
        where = f"{error.filename}: " if error.filename else ""
        print(f"shtools {args.command}: error: {where}{error.strerror or error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
