"""Case files: TOML read into frozen dataclasses, every key checked.

A case says what to simulate; nothing here loads shapes or touches numba (that
is the solver's job). Every key is checked: an unknown key, a missing required
value, a wrong type or a non-physical value raises :class:`CaseError`, whose
message names the file and the key path, e.g.::

    demo.toml: [material] poisson_ratio = 0.5 must be < 0.5
    demo.toml: particles[1].count = -3 must be a positive integer
    demo.toml: invalid TOML: Expected '=' after a key in a key/value pair (at line 4, column 7)

The schema (SI units; rpm is the only non-SI unit, at the user's edge)::

    seed = 1                   # integer >= 0; left out -> drawn (secrets.randbits(32)) and
                               # recorded, so the resolved case carries it
    [run]                      # optional
    deterministic = true       # bit-identical reruns for a seed; the kernels reduce forces per particle in a
                               # fixed order, so every run is (for any thread count): false changes nothing today
    threads = 0                # worker threads, 0 = all cores
    [drum]                     # optional: leave out for free-space tests; all three keys required
    radius = 0.1               # m, > 0
    length = 0.05              # m, > 0   (axis along z, centred at the origin)
    rpm = 30.0                 # revolutions per minute; the sign gives the sense about +z
    [material]                 # optional; defaults are Table 2 of Wang, Liang & Ji
    density = 2500.0           # kg/m^3, > 0
    youngs_modulus = 1e7       # Pa, > 0
    poisson_ratio = 0.3        # 0 <= nu < 0.5
    damping_normal = 0.3       # C_n >= 0
    damping_tangential = 0.3   # C_t >= 0
    friction = 0.3             # mu_s >= 0 (sliding)
    rolling_friction = 0.002   # mu_r >= 0
    [[particles]]              # one table per group, at least one group
    shape = "sphere"           # "sphere", or a path to an A_nm file (.anm, .dat), an analytic spec
                               # (.toml, .json) or a saved template (.h5, .hdf5); relative paths are
                               # resolved against the case file's folder and must exist
    count = 10000              # > 0: placed by the solver's fill (random positions and orientations)
    equivalent_diameter = 0.004  # m, > 0, volume-equivalent; required for "sphere"; for a file it
                               # rescales the shape (left out: the file's own size)
    # instead of count (or with a matching count), explicit initial conditions:
    # positions = [[x, y, z], ...]            (n, 3) m, world frame
    # velocities = [[vx, vy, vz], ...]        (n, 3) m/s, default zero
    # angular_velocities = [[wx, wy, wz], ...]  (n, 3) rad/s world frame, default zero
    # orientations = [[w, x, y, z], ...]      (n, 4) body -> world, normalised on reading,
    #                                         default identity; a zero quaternion is an error
    [[walls]]                  # optional flat walls, in addition to (or instead of) a drum
    type = "plane"             # the only type: an infinite plane
    point = [0.0, 0.0, 0.0]    # m, a point on the plane
    normal = [0.0, 1.0, 0.0]   # non-zero, normalised on reading; particles live on its + side
    [levelset]                 # optional
    cells_per_diameter = 30    # grid cells per equivalent diameter, integer 4 .. 200 (the grid
                               # grows as its cube: 200 is already ~8e6 values a template)
    nodes = 1000               # surface nodes per particle, integer 4 .. 81920 (the faces of the
                               # level-6 icosphere the nodes are drawn from)
    [time]                     # optional
    dt = "auto"                # "auto" (a fraction of the Rayleigh and Hertz times) or seconds > 0
    gravity = [0.0, -9.81, 0.0]  # m/s^2
    settle = 1.0               # s >= 0 of settling before the drum starts
    settle_mode = "time"       # "time": settle for exactly `settle` s; "energy": settle until the
                               # kinetic energy per particle is below settle_energy, at most `settle` s
    settle_energy = 1e-9       # J per particle, > 0 (used by settle_mode = "energy")
    duration = 5.0             # s >= 0 of rotation after settling
    [output]                   # optional
    frame_interval = 0.05      # s > 0 between trajectory frames
    checkpoint_interval = 1.0  # s >= 0 between checkpoints; 0 = no checkpoints
    checkpoints_kept = 3       # integer >= 1: the last K checkpoints are kept
    contacts = true            # whether contacts go into the frames

Cross-checks: a particle (equivalent) diameter must be below the drum radius and
length, and the total particle volume must not exceed 0.55 (random loose
packing, :data:`LOOSE_PACKING`) of the drum volume pi R^2 L. Groups of a shape
file without ``equivalent_diameter`` have an unknown size here and are left out
of these two checks (the solver checks them once the shape is loaded).

API: :func:`load_case` (a file, with ``--set`` style overrides),
:func:`loads_case` (TOML text), :func:`case_from_dict` (a plain dict) and
:func:`case_to_toml` (the resolved case, every default and the seed filled in,
reading back to an equal :class:`Case`).
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

from .laws import DEFAULT_LAW, LAWS, HertzMindlinLaw, LawError, law_keys, make_law
from .physics import effective_modulus, froude_number, shear_modulus

__all__ = [
    "CaseError",
    "Case",
    "Drum",
    "Material",
    "ParticleGroup",
    "Wall",
    "LevelSetOptions",
    "TimeOptions",
    "OutputOptions",
    "RunOptions",
    "load_case",
    "loads_case",
    "case_from_dict",
    "case_to_toml",
    "parse_override",
    "LOOSE_PACKING",
    "SHAPE_SUFFIXES",
]

LOOSE_PACKING = 0.55
"""Largest total particle volume / drum volume accepted (random loose packing)."""

ANM_SUFFIXES = (".anm", ".dat")
SPEC_SUFFIXES = (".toml", ".json")
TEMPLATE_SUFFIXES = (".h5", ".hdf5")
SHAPE_SUFFIXES = ANM_SUFFIXES + SPEC_SUFFIXES + TEMPLATE_SUFFIXES

_INT64_MAX = 2**63 - 1
MAX_CELLS_PER_DIAMETER = 200
MAX_NODES = 81920  # 20 * 4**6: the faces of shtools' node mesh (levelset.DISTANCE_MESH_LEVEL = 6)
_NORM_TOL = 1e-12  # a vector this close to unit length is kept as is (idempotent normalisation)


class CaseError(ValueError):
    """A case file that cannot be used. ``str(err)`` is ``"<source>: <message>"``.

    Attributes: ``source`` (the file name or ``"<dict>"``), ``key`` (the key
    path as printed, e.g. ``"particles[1].count"``, or None), ``line`` (for
    broken TOML, the line number, else None).
    """

    def __init__(self, source, message, key=None, line=None):
        self.source = source
        self.key = key
        self.line = line
        self.detail = message
        super().__init__(f"{source}: {message}")


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class Drum:
    """A rotating cylinder, axis along z, centred at the origin, with two end plates."""

    radius: float
    length: float
    rpm: float

    @property
    def omega(self) -> float:
        """Angular speed in rad/s (signed like rpm, about +z)."""
        return self.rpm * 2.0 * math.pi / 60.0

    def froude(self, g: float = 9.81) -> float:
        """The Froude number omega^2 R / g (physics.froude_number), g in m/s^2."""
        return froude_number(self.omega, self.radius, g)

    @property
    def volume(self) -> float:
        """Inner volume pi R^2 L (m^3)."""
        return math.pi * self.radius**2 * self.length


@dataclass(frozen=True)
class Material:
    """Particle (and wall) material; the defaults are Table 2 of the paper.

    ``law`` picks the contact law (lsdem.laws.LAWS): Table 1's ``"hertz-mindlin"`` (the
    default, with E, nu, C_n, C_t) or ``"linear"``, the spring-dashpot with Coulomb friction
    of most LS-DEM papers and YADE's FrictPhys / CundallStrack, with normal_stiffness and
    shear_stiffness (N/m) or stiffness_ratio (k_s / k_n; k_n then from E and the radii as
    YADE derives it), and damping ratios. Keys of the law not chosen are None; poisson_ratio
    stays a property of the material under either law (the Rayleigh time).
    """

    density: float = 2500.0
    # Table 2's values, as the default law holds them
    youngs_modulus: float = HertzMindlinLaw.youngs_modulus
    poisson_ratio: float = HertzMindlinLaw.poisson_ratio
    damping_normal: float = HertzMindlinLaw.damping_normal
    damping_tangential: float = HertzMindlinLaw.damping_tangential
    friction: float = HertzMindlinLaw.friction
    rolling_friction: float = HertzMindlinLaw.rolling_friction
    law: str = DEFAULT_LAW
    normal_stiffness: float | None = None
    shear_stiffness: float | None = None
    stiffness_ratio: float | None = None
    damping_ratio: float | None = None
    damping_ratio_tangential: float | None = None

    def contact_law(self):
        """The law's parameters (lsdem.laws.HertzMindlinLaw or LinearLaw), checked."""
        values = {key: getattr(self, key) for key in law_keys(self.law) if getattr(self, key) is not None}
        return make_law(self.law, values)

    @property
    def effective_modulus(self) -> float:
        """E* = E / (2 (1 - nu^2)) (Pa) for two bodies of this material (physics.effective_modulus)."""
        return effective_modulus(self.youngs_modulus, self.poisson_ratio)

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) (Pa) (physics.shear_modulus)."""
        return shear_modulus(self.youngs_modulus, self.poisson_ratio)


@dataclass(frozen=True)
class ParticleGroup:
    """One ``[[particles]]`` table.

    ``shape`` is ``"sphere"`` or an absolute path (resolved on reading).
    ``count`` is always set (the number of rows of ``positions`` for an explicit
    group). The explicit arrays are tuples of tuples (hashable, comparable);
    ``velocities``, ``angular_velocities`` and ``orientations`` are None where
    not given (zero, zero and identity) and are only allowed with ``positions``.
    """

    shape: str
    count: int
    equivalent_diameter: float | None = None
    positions: tuple | None = None
    velocities: tuple | None = None
    angular_velocities: tuple | None = None
    orientations: tuple | None = None

    @property
    def shape_kind(self) -> str:
        """"sphere", "anm", "spec" or "template" (from the file suffix)."""
        if self.shape == "sphere":
            return "sphere"
        suffix = os.path.splitext(self.shape)[1].lower()
        if suffix in ANM_SUFFIXES:
            return "anm"
        if suffix in SPEC_SUFFIXES:
            return "spec"
        return "template"

    @property
    def explicit(self) -> bool:
        """True when the group gives its positions (no random fill)."""
        return self.positions is not None

    @property
    def particle_volume(self) -> float | None:
        """Volume of one particle from the equivalent diameter (None when unknown)."""
        if self.equivalent_diameter is None:
            return None
        return math.pi / 6.0 * self.equivalent_diameter**3

    def arrays(self):
        """The explicit initial conditions as float64 numpy arrays, defaults filled in.

        Returns a dict with ``positions`` (n, 3), ``velocities`` (n, 3),
        ``angular_velocities`` (n, 3) and ``orientations`` (n, 4); raises
        ValueError for a count group (its positions come from the fill).
        """
        import numpy as np

        if self.positions is None:
            raise ValueError("a count group has no explicit positions")
        n = self.count
        out = {"positions": np.array(self.positions, dtype=np.float64).reshape(n, 3)}
        for name, width, default in (
            ("velocities", 3, None),
            ("angular_velocities", 3, None),
            ("orientations", 4, (1.0, 0.0, 0.0, 0.0)),
        ):
            value = getattr(self, name)
            if value is not None:
                out[name] = np.array(value, dtype=np.float64).reshape(n, width)
            elif default is None:
                out[name] = np.zeros((n, width))
            else:
                out[name] = np.tile(np.array(default), (n, 1))
        return out


@dataclass(frozen=True)
class Wall:
    """An infinite flat wall through ``point`` with unit ``normal`` (particles on the + side)."""

    point: tuple
    normal: tuple
    type: str = "plane"


@dataclass(frozen=True)
class LevelSetOptions:
    cells_per_diameter: int = 30
    nodes: int = 1000


@dataclass(frozen=True)
class TimeOptions:
    """``dt`` is "auto" or seconds. ``settle_mode`` "time": settle exactly ``settle`` s;
    "energy": until the kinetic energy per particle is below ``settle_energy`` J,
    at most ``settle`` s. Then ``duration`` s of rotation."""

    dt: float | str = "auto"
    gravity: tuple = (0.0, -9.81, 0.0)
    settle: float = 1.0
    settle_mode: str = "time"
    settle_energy: float = 1e-9
    duration: float = 5.0

    @property
    def auto_dt(self) -> bool:
        return self.dt == "auto"

    @property
    def gravity_magnitude(self) -> float:
        return math.sqrt(sum(g * g for g in self.gravity))


@dataclass(frozen=True)
class OutputOptions:
    """``checkpoint_interval`` 0 writes no checkpoints; the last ``checkpoints_kept`` are kept."""

    frame_interval: float = 0.05
    checkpoint_interval: float = 1.0
    checkpoints_kept: int = 3
    contacts: bool = True


@dataclass(frozen=True)
class RunOptions:
    deterministic: bool = True
    threads: int = 0  # 0 = all cores


@dataclass(frozen=True)
class Case:
    """A whole case. ``source`` and ``seed_drawn`` (True when the seed was drawn,
    not read) are bookkeeping and take no part in equality."""

    seed: int
    particles: tuple
    drum: Drum | None = None
    walls: tuple = ()
    material: Material = field(default_factory=Material)
    levelset: LevelSetOptions = field(default_factory=LevelSetOptions)
    time: TimeOptions = field(default_factory=TimeOptions)
    output: OutputOptions = field(default_factory=OutputOptions)
    run: RunOptions = field(default_factory=RunOptions)
    source: str = field(default="<dict>", compare=False)
    seed_drawn: bool = field(default=False, compare=False)

    @property
    def n_particles(self) -> int:
        return sum(group.count for group in self.particles)

    def seed_sequence(self):
        """The ``numpy.random.SeedSequence`` every random choice of the run comes from."""
        import numpy as np

        return np.random.SeedSequence(self.seed)

    def to_dict(self) -> dict:
        """The resolved case as plain TOML-able data (``case_from_dict`` reads it back)."""
        out = {"seed": self.seed, "run": _fields(self.run)}
        if self.drum is not None:
            out["drum"] = _fields(self.drum)
        out["material"] = _fields(self.material)
        if out["material"]["law"] == DEFAULT_LAW:  # resolved cases of the default law read as before
            del out["material"]["law"]
        out["levelset"] = _fields(self.levelset)
        out["time"] = _fields(self.time)
        out["output"] = _fields(self.output)
        out["particles"] = [_fields(group) for group in self.particles]
        if self.walls:
            out["walls"] = [{"type": w.type, "point": list(w.point), "normal": list(w.normal)} for w in self.walls]
        return out


def _fields(obj):
    out = {}
    for name in obj.__dataclass_fields__:
        value = getattr(obj, name)
        if value is None:
            continue
        if isinstance(value, tuple):
            value = [list(v) if isinstance(v, tuple) else v for v in value]
        out[name] = value
    return out


# --------------------------------------------------------------------------- key paths and errors

_TABLES = ("run", "drum", "material", "levelset", "time", "output")
_ARRAYS = ("particles", "walls")
_TOP_KEYS = ("seed",) + _TABLES + _ARRAYS


def _format_path(path):
    """('material', 'poisson_ratio') -> '[material] poisson_ratio'; ('particles', 1, 'count')
    -> 'particles[1].count'; ('time', 'gravity', 2) -> '[time] gravity[2]'."""
    if not path:
        return "(top level)"
    head, rest = path[0], list(path[1:])
    if head in _TABLES:
        if not rest:
            return f"[{head}]"
        text = f"[{head}] {_toml_key(str(rest.pop(0)))}"
    elif head in _ARRAYS:
        text = str(head)
        if rest and isinstance(rest[0], int):
            text += f"[{rest.pop(0)}]"
        if rest and isinstance(rest[0], str):
            text += f".{_toml_key(rest.pop(0))}"
    else:
        text = _toml_key(str(head))
    for part in rest:
        text += f"[{part}]" if isinstance(part, int) else f".{_toml_key(str(part))}"
    return text


def _show(value, limit=60):
    """A value as it would read in TOML, cut short."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = _toml_string(value)
    elif isinstance(value, float):
        text = repr(value)
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {_show(v, 20)}" for k, v in list(value.items())[:4]) + (", ..." if len(value) > 4 else "") + "}"
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(_show(v, 20) for v in list(value)[:4]) + (", ..." if len(value) > 4 else "") + "]"
    else:
        text = repr(value)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text


class _Context:
    def __init__(self, source, base_dir, overridden):
        self.source = source
        self.base_dir = base_dir
        self.overridden = overridden  # {path tuple: override text}

    def error(self, path, message, value=...):
        key = _format_path(path)
        if value is ...:
            text = f"{key} {message}"
        else:
            text = f"{key} = {_show(value)} {message}"
        for prefix_len in range(len(path), 0, -1):
            origin = self.overridden.get(tuple(path[:prefix_len]))
            if origin is not None:
                text += f" (from --set {origin})"
                break
        return CaseError(self.source, text, key=key)


# --------------------------------------------------------------------------- scalar checks


def _is_bool(value):
    kind = type(value)
    return isinstance(value, bool) or (kind.__module__ == "numpy" and kind.__name__ in ("bool_", "bool"))


def _number(ctx, path, value, *, gt=None, ge=None, lt=None, le=None):
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise ctx.error(path, "must be a number", value)
    try:
        x = float(value)
    except (OverflowError, TypeError, ValueError):
        raise ctx.error(path, "must be a finite number", value) from None
    if not math.isfinite(x):
        raise ctx.error(path, "must be a finite number", value)
    if gt is not None and not x > gt:
        raise ctx.error(path, f"must be > {gt}", value)
    if ge is not None and not x >= ge:
        raise ctx.error(path, f"must be >= {ge}", value)
    if lt is not None and not x < lt:
        raise ctx.error(path, f"must be < {lt}", value)
    if le is not None and not x <= le:
        raise ctx.error(path, f"must be <= {le}", value)
    return x


def _integer(ctx, path, value, *, ge, what, le=_INT64_MAX):
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise ctx.error(path, f"must be {what}", value)
    n = int(value)
    if n < ge or n > le:
        raise ctx.error(path, f"must be {what}", value)
    return n


def _boolean(ctx, path, value):
    if not _is_bool(value):
        raise ctx.error(path, "must be true or false", value)
    return bool(value)


def _string(ctx, path, value, choices=None):
    if not isinstance(value, str):
        raise ctx.error(path, "must be a string", value)
    if choices is not None and value not in choices:
        options = " or ".join(_toml_string(c) for c in choices)
        raise ctx.error(path, f"must be {options}", value)
    return value


def _vector(ctx, path, value, n):
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ctx.error(path, f"must be a list of {n} numbers", value)
    return tuple(_number(ctx, path + (i,), v) for i, v in enumerate(value))


def _rows(ctx, path, value, width, n=None):
    """An (n, width) list of finite numbers as a tuple of tuples."""
    if hasattr(value, "tolist") and not isinstance(value, (list, tuple)):
        value = value.tolist()  # a numpy array handed to case_from_dict
    if not isinstance(value, (list, tuple)) or len(value) == 0:
        raise ctx.error(path, f"must be a non-empty (n, {width}) list: one row of {width} numbers a particle", value)
    if n is not None and len(value) != n:
        raise ctx.error(path, f"has {len(value)} rows; it must match the {n} rows of positions")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, (list, tuple)) or len(row) != width:
            raise ctx.error(path + (i,), f"must be a list of {width} numbers", row)
        rows.append(tuple(_number(ctx, path + (i, j), v) for j, v in enumerate(row)))
    return tuple(rows)


def _unit(ctx, path, vec, what):
    norm = math.sqrt(sum(v * v for v in vec))
    if not norm > 0.0 or not math.isfinite(norm):
        raise ctx.error(path, f"must be a non-zero {what}", list(vec))
    if abs(norm - 1.0) <= _NORM_TOL:
        return tuple(vec)
    return tuple(v / norm for v in vec)


# --------------------------------------------------------------------------- tables


def _table(ctx, data, path, known, required=()):
    """Check that ``data`` is a table with only ``known`` keys and all ``required`` ones."""
    if not isinstance(data, dict):
        raise ctx.error(path, "must be a table", data)
    for key in data:
        if not isinstance(key, str) or key not in known:
            hint = difflib.get_close_matches(str(key), known, n=1)
            homes = [t for t in _TABLES + _ARRAYS if not path and key in _SECTION_KEYS.get(t, ())]
            if path and key in _TOP_KEYS:
                extra = " (it belongs at the top level, before any [table])"
            elif homes:
                extra = f" (it belongs in [{homes[0]}])" if homes[0] in _TABLES else f" (it belongs in [[{homes[0]}]])"
            elif hint:
                extra = f" (did you mean '{hint[0]}'?)"
            else:
                extra = f" (known keys: {', '.join(known)})"
            raise ctx.error(path + (str(key),), "is not a known key" + extra)
    for key in required:
        if key not in data:
            raise ctx.error(path + (key,), "is required")
    return data


_SECTION_KEYS = {
    "run": ("deterministic", "threads"),
    "drum": ("radius", "length", "rpm"),
    "material": tuple(Material.__dataclass_fields__),
    "levelset": tuple(LevelSetOptions.__dataclass_fields__),
    "time": tuple(TimeOptions.__dataclass_fields__),
    "output": tuple(OutputOptions.__dataclass_fields__),
    "particles": tuple(ParticleGroup.__dataclass_fields__),
    "walls": ("type", "point", "normal"),
}


def _read_drum(ctx, data):
    path = ("drum",)
    _table(ctx, data, path, ("radius", "length", "rpm"), required=("radius", "length", "rpm"))
    return Drum(
        radius=_number(ctx, path + ("radius",), data["radius"], gt=0),
        length=_number(ctx, path + ("length",), data["length"], gt=0),
        rpm=_number(ctx, path + ("rpm",), data["rpm"]),
    )


SHARED_MATERIAL_KEYS = ("law", "density", "poisson_ratio")
"""[material] keys of every law: poisson_ratio is a property of the material (the Rayleigh time
of ``dt = "auto"`` reads it) even where the law does not (the linear law's k_s is its own key)."""


def _read_material(ctx, data):
    path = ("material",)
    d = Material()
    _table(ctx, data, path, tuple(Material.__dataclass_fields__))

    def get(key, **limits):
        return _number(ctx, path + (key,), data.get(key, getattr(d, key)), **limits)

    law = data.get("law", DEFAULT_LAW)
    if law not in LAWS:
        raise ctx.error(path + ("law",), "must be one of " + " | ".join(f'"{name}"' for name in LAWS), law)
    own = law_keys(law)
    for key in data:
        if key not in own and key not in SHARED_MATERIAL_KEYS and any(key in law_keys(other) for other in LAWS):
            raise ctx.error(path + (key,), f'is a parameter of another law, not of law = "{law}"')

    def optional(key, **limits):
        return _number(ctx, path + (key,), data[key], **limits) if key in data else None

    if law == DEFAULT_LAW:
        material = Material(
            density=get("density", gt=0),
            youngs_modulus=get("youngs_modulus", gt=0),
            poisson_ratio=get("poisson_ratio", ge=0, lt=0.5),
            damping_normal=get("damping_normal", ge=0),
            damping_tangential=get("damping_tangential", ge=0),
            friction=get("friction", ge=0),
            rolling_friction=get("rolling_friction", ge=0),
        )
    else:
        # Table 1's damping keys are None: the linear law reads its damping ratios instead
        material = Material(
            density=get("density", gt=0), youngs_modulus=get("youngs_modulus", gt=0),
            poisson_ratio=get("poisson_ratio", ge=0, lt=0.5),
            damping_normal=None, damping_tangential=None, friction=get("friction", ge=0),
            rolling_friction=get("rolling_friction", ge=0), law=law,
            normal_stiffness=optional("normal_stiffness", gt=0), shear_stiffness=optional("shear_stiffness", ge=0),
            stiffness_ratio=optional("stiffness_ratio", ge=0),
            damping_ratio=optional("damping_ratio", ge=0) or 0.0,
            damping_ratio_tangential=optional("damping_ratio_tangential", ge=0) or 0.0,
        )
    try:
        material.contact_law()
    except LawError as error:
        name = error.key.split()[-1]
        raise ctx.error(path + (name,), error.detail.replace(f"{error.key} ", "", 1)) from None
    return material


def _read_levelset(ctx, data):
    path = ("levelset",)
    d = LevelSetOptions()
    _table(ctx, data, path, tuple(LevelSetOptions.__dataclass_fields__))
    return LevelSetOptions(
        cells_per_diameter=_integer(
            ctx, path + ("cells_per_diameter",), data.get("cells_per_diameter", d.cells_per_diameter),
            ge=4, le=MAX_CELLS_PER_DIAMETER, what=f"an integer >= 4 (and <= {MAX_CELLS_PER_DIAMETER})",
        ),
        nodes=_integer(ctx, path + ("nodes",), data.get("nodes", d.nodes), ge=4, le=MAX_NODES,
                       what=f"an integer >= 4 (and <= {MAX_NODES})"),
    )


def _read_time(ctx, data):
    path = ("time",)
    d = TimeOptions()
    _table(ctx, data, path, tuple(TimeOptions.__dataclass_fields__))
    dt = data.get("dt", d.dt)
    if isinstance(dt, str):
        if dt != "auto":
            raise ctx.error(path + ("dt",), 'must be "auto" or a time step in seconds > 0', dt)
    elif _is_bool(dt) or not isinstance(dt, numbers.Real):
        raise ctx.error(path + ("dt",), 'must be "auto" or a time step in seconds > 0', dt)
    else:
        dt = _number(ctx, path + ("dt",), dt, gt=0)
    return TimeOptions(
        dt=dt,
        gravity=_vector(ctx, path + ("gravity",), data.get("gravity", d.gravity), 3),
        settle=_number(ctx, path + ("settle",), data.get("settle", d.settle), ge=0),
        settle_mode=_string(ctx, path + ("settle_mode",), data.get("settle_mode", d.settle_mode), ("time", "energy")),
        settle_energy=_number(ctx, path + ("settle_energy",), data.get("settle_energy", d.settle_energy), gt=0),
        duration=_number(ctx, path + ("duration",), data.get("duration", d.duration), ge=0),
    )


def _read_output(ctx, data):
    path = ("output",)
    d = OutputOptions()
    _table(ctx, data, path, tuple(OutputOptions.__dataclass_fields__))
    return OutputOptions(
        frame_interval=_number(ctx, path + ("frame_interval",), data.get("frame_interval", d.frame_interval), gt=0),
        checkpoint_interval=_number(
            ctx, path + ("checkpoint_interval",), data.get("checkpoint_interval", d.checkpoint_interval), ge=0
        ),
        checkpoints_kept=_integer(
            ctx, path + ("checkpoints_kept",), data.get("checkpoints_kept", d.checkpoints_kept),
            ge=1, what="a positive integer",
        ),
        contacts=_boolean(ctx, path + ("contacts",), data.get("contacts", d.contacts)),
    )


def _read_run(ctx, data):
    path = ("run",)
    d = RunOptions()
    _table(ctx, data, path, tuple(RunOptions.__dataclass_fields__))
    return RunOptions(
        deterministic=_boolean(ctx, path + ("deterministic",), data.get("deterministic", d.deterministic)),
        threads=_integer(
            ctx, path + ("threads",), data.get("threads", d.threads), ge=0, what="an integer >= 0 (0 = all cores)"
        ),
    )


def _resolve_shape(ctx, path, value):
    shape = _string(ctx, path, value)
    if shape == "sphere":
        return shape
    if not shape.strip():
        raise ctx.error(path, 'must be "sphere" or a path to a shape file', shape)
    suffix = os.path.splitext(shape)[1].lower()
    if suffix not in SHAPE_SUFFIXES:
        raise ctx.error(
            path,
            'must be "sphere" or a shape file ending in ' + ", ".join(SHAPE_SUFFIXES)
            + " (A_nm file, analytic spec or template)",
            shape,
        )
    try:
        full = os.path.normpath(os.path.join(ctx.base_dir, os.path.expanduser(shape)))
        exists = os.path.isfile(full)
    except (OSError, ValueError, TypeError):
        raise ctx.error(path, "is not a usable file path", shape) from None
    if not exists:
        raise ctx.error(path, f"names no file (looked for {full})", shape)
    return full


_GROUP_KEYS = tuple(ParticleGroup.__dataclass_fields__)


def _read_group(ctx, i, data):
    path = ("particles", i)
    _table(ctx, data, path, _GROUP_KEYS, required=("shape",))
    shape = _resolve_shape(ctx, path + ("shape",), data["shape"])
    diameter = None
    if "equivalent_diameter" in data:
        diameter = _number(ctx, path + ("equivalent_diameter",), data["equivalent_diameter"], gt=0)
    elif shape == "sphere":
        raise ctx.error(path + ("equivalent_diameter",), 'is required for shape = "sphere"')
    count = None
    if "count" in data:
        count = _integer(ctx, path + ("count",), data["count"], ge=1, what="a positive integer")
    positions = velocities = angular_velocities = orientations = None
    if "positions" in data:
        positions = _rows(ctx, path + ("positions",), data["positions"], 3)
        n = len(positions)
        if count is not None and count != n:
            raise ctx.error(path + ("count",), f"does not match the {n} rows of positions", count)
        count = n
        if "velocities" in data:
            velocities = _rows(ctx, path + ("velocities",), data["velocities"], 3, n)
        if "angular_velocities" in data:
            angular_velocities = _rows(ctx, path + ("angular_velocities",), data["angular_velocities"], 3, n)
        if "orientations" in data:
            rows = _rows(ctx, path + ("orientations",), data["orientations"], 4, n)
            orientations = tuple(
                _unit(ctx, path + ("orientations", k), q, "quaternion (w, x, y, z)") for k, q in enumerate(rows)
            )
    else:
        for key in ("velocities", "angular_velocities", "orientations"):
            if key in data:
                raise ctx.error(path + (key,), "needs positions (a count group is placed by the fill, at rest)")
        if count is None:
            raise ctx.error(path, "needs either count or positions")
    return ParticleGroup(
        shape=shape,
        count=count,
        equivalent_diameter=diameter,
        positions=positions,
        velocities=velocities,
        angular_velocities=angular_velocities,
        orientations=orientations,
    )


def _read_wall(ctx, i, data):
    path = ("walls", i)
    _table(ctx, data, path, ("type", "point", "normal"), required=("type", "point", "normal"))
    kind = _string(ctx, path + ("type",), data["type"], ("plane",))
    point = _vector(ctx, path + ("point",), data["point"], 3)
    normal = _unit(ctx, path + ("normal",), _vector(ctx, path + ("normal",), data["normal"], 3), "vector")
    return Wall(point=point, normal=normal, type=kind)


def _array_of_tables(ctx, data, key):
    value = data.get(key, [])
    if not isinstance(value, (list, tuple)):
        raise ctx.error((key,), f"must be an array of tables ([[{key}]])", value)
    return value


def _check_fit(ctx, drum, groups):
    volume = 0.0
    largest = (0.0, None)
    for i, group in enumerate(groups):
        d = group.equivalent_diameter
        if d is None:
            continue
        path = ("particles", i, "equivalent_diameter")
        if d >= drum.radius:
            raise ctx.error(path, f"must be < [drum] radius = {drum.radius!r}: the particle cannot fit in the drum", d)
        if d >= drum.length:
            raise ctx.error(path, f"must be < [drum] length = {drum.length!r}: the particle cannot fit in the drum", d)
        share = group.count * group.particle_volume
        volume += share
        largest = max(largest, (share, i), key=lambda item: item[0])
    fraction = volume / drum.volume
    if fraction > LOOSE_PACKING:
        share, i = largest
        raise ctx.error(
            ("particles",),
            f"(count x equivalent_diameter) fill {fraction:.3g} of the drum volume ({volume:.4g} of {drum.volume:.4g} m^3, "
            f"[drum] radius and length), above the random loose packing fraction {LOOSE_PACKING}: "
            f"the particles cannot fit (particles[{i}].count = {groups[i].count} takes {share / drum.volume:.3g} of it)",
        )


def _build(data, ctx):
    if not isinstance(data, dict):
        raise CaseError(ctx.source, "a case must be a table of keys")
    _table(ctx, data, (), _TOP_KEYS)
    seed_drawn = "seed" not in data
    if seed_drawn:
        seed = secrets.randbits(32)
    else:
        seed = _integer(ctx, ("seed",), data["seed"], ge=0, what="an integer >= 0")
    run = _read_run(ctx, data.get("run", {}))
    drum = _read_drum(ctx, data["drum"]) if "drum" in data else None
    material = _read_material(ctx, data.get("material", {}))
    levelset = _read_levelset(ctx, data.get("levelset", {}))
    time = _read_time(ctx, data.get("time", {}))
    output = _read_output(ctx, data.get("output", {}))
    raw_groups = _array_of_tables(ctx, data, "particles")
    if not raw_groups:
        raise ctx.error(("particles",), "is required: at least one [[particles]] group")
    groups = tuple(_read_group(ctx, i, g) for i, g in enumerate(raw_groups))
    walls = tuple(_read_wall(ctx, i, w) for i, w in enumerate(_array_of_tables(ctx, data, "walls")))
    if drum is not None:
        _check_fit(ctx, drum, groups)
    return Case(
        seed=seed,
        particles=groups,
        drum=drum,
        walls=walls,
        material=material,
        levelset=levelset,
        time=time,
        output=output,
        run=run,
        source=ctx.source,
        seed_drawn=seed_drawn,
    )


# --------------------------------------------------------------------------- overrides


def parse_override(text):
    """``"drum.rpm=40"`` -> (("drum", "rpm"), 40.0). The value is read as a TOML value;
    one that is not valid TOML is taken as a bare string (``time.dt=auto``). Array
    entries are addressed by index: ``particles.0.count=200``."""
    if not isinstance(text, str) or "=" not in text:
        raise ValueError(f"--set {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    parts = key.split(".")
    if not key or any(not p.strip() for p in parts):
        raise ValueError(f"--set {text}: expected section.key=value")
    path = tuple(int(p) if re.fullmatch(r"-?\d+", p.strip()) else p.strip() for p in parts)
    try:
        parsed = tomllib.loads(f"v = {raw}")
        if set(parsed) != {"v"}:
            raise ValueError
        value = parsed["v"]
    except (tomllib.TOMLDecodeError, ValueError):
        value = raw
    return path, value


def _apply_overrides(ctx_source, data, overrides):
    overridden = {}
    for text in overrides:
        try:
            path, value = parse_override(text)
        except ValueError as exc:
            raise CaseError(ctx_source, str(exc)) from None
        node = data
        for depth, part in enumerate(path[:-1]):
            where = _format_path(path[: depth + 1])
            if isinstance(node, dict):
                if isinstance(part, int):
                    raise CaseError(ctx_source, f"--set {text}: {_format_path(path[:depth])} is a table, not an array")
                node = node.setdefault(part, {})
            elif isinstance(node, list):
                if not isinstance(part, int):
                    raise CaseError(ctx_source, f"--set {text}: {_format_path(path[:depth])} is an array; give an index")
                if not -len(node) <= part < len(node):
                    raise CaseError(
                        ctx_source, f"--set {text}: {where} does not exist ({len(node)} entries)", key=where
                    )
                part = part % len(node)
                node = node[part]
            else:
                raise CaseError(ctx_source, f"--set {text}: {_format_path(path[:depth])} is not a table")
            path = path[:depth] + (part,) + path[depth + 1 :]
        last = path[-1]
        if isinstance(node, dict) and isinstance(last, str):
            node[last] = value
        elif isinstance(node, list) and isinstance(last, int) and -len(node) <= last < len(node):
            last = last % len(node)
            node[last] = value
            path = path[:-1] + (last,)
        elif not isinstance(node, (dict, list)):
            raise CaseError(ctx_source, f"--set {text}: {_format_path(path[:-1])} is not a table")
        else:
            raise CaseError(ctx_source, f"--set {text}: {_format_path(path)} cannot be set")
        overridden[path] = text
    return overridden


def _copy(data):
    if isinstance(data, dict):
        return {k: _copy(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [_copy(v) for v in data]
    return data


# --------------------------------------------------------------------------- public readers


def case_from_dict(data, source="<dict>", *, base_dir=None, overrides=()):
    """A Case from plain data (as ``tomllib`` gives it). Relative shape paths are
    resolved against ``base_dir`` (default: the current folder)."""
    data = _copy(data)
    overridden = _apply_overrides(source, data, overrides) if isinstance(data, dict) else {}
    ctx = _Context(source, os.path.abspath(base_dir if base_dir is not None else os.getcwd()), overridden)
    return _build(data, ctx)


def _parse_toml(text, source):
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        line = int(match.group(1)) if match else None
        message = str(exc)
        if line is None:  # "(at end of document)": the last line
            line = text.rstrip("\n").count("\n") + 1
            message = message.replace("(at end of document)", f"(at the end of the document, line {line})")
            if f"line {line}" not in message:
                message += f" (line {line})"
        raise CaseError(source, f"invalid TOML: {message}", line=line) from None


def loads_case(text, source="<string>", *, base_dir=None, overrides=()):
    """A Case from TOML text."""
    return case_from_dict(_parse_toml(text, source), source, base_dir=base_dir, overrides=overrides)


def load_case(path, overrides=()):
    """A Case from a TOML file. ``overrides`` are ``section.key=value`` strings (the
    CLI's ``--set``), applied before checking. Relative shape paths are resolved
    against the file's folder."""
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CaseError(source, f"cannot read the case file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise CaseError(source, f"invalid TOML: not UTF-8 text ({exc.reason} at line {line}, byte {exc.start})",
                        line=line) from None
    data = _parse_toml(text, source)
    return case_from_dict(data, source, base_dir=path.parent, overrides=overrides)


# --------------------------------------------------------------------------- writer


def _toml_string(text):
    out = ['"']
    for ch in text:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(key):
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


def toml_value(value, indent=""):
    """``value`` (bool, integer, finite real, string, or a list of them) as TOML text: reals by
    repr, so they read back to the same bits; a list of lists one row a line under ``indent``.
    Also what the study writes its ``--set`` overrides with."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if not math.isfinite(x):
            raise ValueError(f"cannot write the non-finite number {x!r}")
        return repr(x)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, (list, tuple)) for v in value):
            inner = indent + "  "
            rows = "".join(f"{inner}{toml_value(v, inner)},\n" for v in value)
            return "[\n" + rows + indent + "]"
        return "[" + ", ".join(toml_value(v, indent) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _dump_table(lines, table):
    for key, value in table.items():
        lines.append(f"{_toml_key(key)} = {toml_value(value)}")


def case_to_toml(case: Case) -> str:
    """The resolved case as TOML text: every default and the seed filled in, shape
    paths absolute. ``load_case`` of this text gives an equal Case."""
    data = case.to_dict()
    lines = ["# lsdem resolved case: every default and the seed filled in"]
    if case.source and case.source not in ("<dict>", "<string>"):
        lines.append(f"# read from {case.source}".replace("\n", " "))
    lines.append(f"seed = {toml_value(data.pop('seed'))}")
    arrays = {key: data.pop(key) for key in _ARRAYS if key in data}
    for key, table in data.items():
        lines += ["", f"[{key}]"]
        _dump_table(lines, table)
    for key, entries in arrays.items():
        for entry in entries:
            lines += ["", f"[[{key}]]"]
            _dump_table(lines, entry)
    return "\n".join(lines) + "\n"
