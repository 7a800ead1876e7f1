"""Terrain suite: flat, rough, gravel, grass, a foam mattress and a mixed course, added to a robot MjSpec.

World frame: z up, x forward. The robot starts at the origin facing +x with its soles at z = 0; every
terrain has a flat start pad at z = 0 around the origin, and the terrain proper lies ahead of it in +x.
The controller never sees the terrain: ``TerrainInfo.height_at`` is for evaluation only.

Layout of the heightfield terrains (rough, gravel, grass) and of the mixed course, along +x::

    [pad_start, pad_end]  flat start pad (a box, top at z = 0)
    [pad_end, ...]        one patch (rough/gravel/grass) or a seeded chain of patches (mixed); every
                          heightfield patch ramps from z = 0 over ``blend_length`` at both of its ends
    [..., +END_PAD]       flat end pad
    everywhere else       a catch-all plane at z = OUTSIDE_Z (below every heightfield)

``flat`` is a plane at z = 0; ``mattress`` is the plane at z = 0 with the mattress on it.

The mattress is a grid of rigid, flat-topped foam tiles, each on a vertical slide joint with a spring
and a damper sized from the foam's stiffness and damping per unit area (a Winkler foundation).
docs/terrain.md gives the measurements behind that choice (against direct soft contacts, flex and
sphere-topped tiles) and its limits (a tilt dead band below ~10-25 % of the tipping moment, a sink
that varies by 1.6x with the sole's position over the grid).

Contact conventions: terrain geoms use contype=0, conaffinity=1 (they collide with the robot's
geoms whose contype has bit 1, and never with each other) and priority=1, so the contact takes its
friction, condim, solref and solimp from the terrain. ``spec.option`` is left untouched; tile springs read
``spec.option.timestep`` and ``spec.option.gravity`` (set by the robot MJCF before ``add_terrain``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter

from toro_gym._validate import check_choice, check_range
from toro_gym.constants import FOOT_LENGTH, FOOT_WIDTH, TOTAL_MASS

TERRAINS = ("flat", "rough", "gravel", "grass", "mattress", "mixed")
PATCH_KINDS = ("rough", "gravel", "grass", "mattress")
"""Kinds of patch the mixed course chains."""

OUTSIDE_Z = -0.1
"""Height of the catch-all plane under the heightfield terrains and the mixed course, m."""
END_PAD = 1.0
"""Length of the flat pad after the last patch, m."""
PREFIX = "terrain_"
"""Every spec element the terrain adds is named with this prefix."""

_HFIELD_MIN_SPACING = 0.02
"""Finest heightfield grid, m. MuJoCo keeps at most 50 contacts per geom pair; a 0.22 x 0.12 m sole box on
a finer grid overlaps so many cells that the kept contacts stop holding it and it sinks through."""
_TILE_GAP = 0.001
"""Gap between neighbouring mattress tiles, m."""
_TILE_OMEGA_DT = 0.5
"""Upper bound on a tile's natural frequency times the timestep."""
_TILE_DAMPING_STEP = 2.5
"""Upper bound on timestep x damping / moving mass of a tile. implicitfast integrates joint damping
implicitly but the contact solver does not see it; past about 5 a light, heavily damped tile under a sole
sets off a 40 Hz rocking limit cycle (docs/terrain.md). Armature is added to keep both bounds."""
_RGBA = {"rough": [0.55, 0.45, 0.35, 1], "gravel": [0.5, 0.5, 0.52, 1], "grass": [0.3, 0.55, 0.25, 1]}
_FRICTION_SPIN_ROLL = (0.005, 0.0001)
"""Torsional and rolling friction of every terrain geom (MuJoCo defaults)."""


def _ramp(t: np.ndarray) -> np.ndarray:
    """C^2 quintic smoothstep, 0 at t <= 0 and 1 at t >= 1."""
    t = np.clip(t, 0.0, 1.0)
    return t**3 * (10.0 + t * (-15.0 + 6.0 * t))


_RANGES = {  # field: (lo, hi, unit)
    "pad_start": (-10.0, -0.5, "m"),
    "pad_end": (0.6, 2.0, "m"),
    "length": (6.0, 50.0, "m"),
    "half_width": (1.0, 10.0, "m"),
    "blend_length": (0.05, 1.0, "m"),
    "flat_friction": (0.05, 2.0, ""),
    "rough_amplitude": (0.0, 0.08, "m"),
    "rough_correlation_length": (0.08, 2.0, "m"),
    "rough_friction": (0.05, 2.0, ""),
    "gravel_amplitude": (0.0, 0.05, "m"),
    "gravel_wavelength": (0.08, 0.5, "m"),
    "gravel_friction": (0.05, 2.0, ""),
    "grass_amplitude": (0.0, 0.05, "m"),
    "grass_correlation_length": (0.08, 2.0, "m"),
    "grass_friction": (0.05, 2.0, ""),
    "grass_timeconst": (0.002, 0.5, "s"),
    "grass_dampratio": (0.1, 10.0, ""),
    "grass_soft_width": (1e-4, 0.1, "m"),
    "mattress_start": (0.6, 5.0, "m"),
    "mattress_length": (0.5, 10.0, "m"),
    "mattress_width": (0.3, 2.0, "m"),
    "mattress_thickness": (0.02, 0.3, "m"),
    "mattress_density": (5.0, 200.0, "kg/m^3"),
    "mattress_stiffness": (1e4, 1e8, "N/m^3"),
    "mattress_damping": (0.0, 1e7, "N s/m^3"),
    "mattress_tile_pitch": (0.03, 0.2, "m"),
    "mattress_fine_half_width": (0.05, 1.0, "m"),
    "mattress_friction": (0.05, 2.0, ""),
    "mixed_patch_min": (0.5, 5.0, "m"),
    "mixed_patch_max": (0.5, 5.0, "m"),
}

@dataclass(frozen=True)
class TerrainConfig:
    """Terrain parameters, SI units. One config holds the fields of every kind (the mixed course uses them
    all); ``TerrainConfig.default(name)`` gives a terrain's defaults, ``dataclasses.replace`` changes
    fields. Heights are peak values: a heightfield of amplitude A spans [-A, A] before blending."""

    name: str = "flat"
    # layout (m)
    pad_start: float = -1.5
    pad_end: float = 0.7
    length: float = 7.0
    half_width: float = 1.5
    blend_length: float = 0.3
    # contact
    condim: int = 3
    flat_friction: float = 1.0
    # rough: Gaussian random field with autocorrelation exp(-r^2 / correlation_length^2)
    rough_amplitude: float = 0.02
    rough_correlation_length: float = 0.25
    rough_friction: float = 1.0
    # gravel: independent heights, uniform in [-A, A], on a grid of wavelength/4: along any grid line the
    # mean distance between upward zero crossings is the wavelength
    gravel_amplitude: float = 0.01
    gravel_wavelength: float = 0.08
    gravel_friction: float = 0.7
    # grass: gentle Gaussian random field, soft contact (MuJoCo solref/solimp), lower friction
    grass_amplitude: float = 0.01
    grass_correlation_length: float = 0.4
    grass_friction: float = 0.5
    grass_timeconst: float = 0.1
    grass_dampratio: float = 1.0
    grass_soft_width: float = 0.02
    # mattress: foam tiles on slide joints (Winkler foundation)
    mattress_start: float = 1.0
    mattress_length: float = 2.0
    mattress_width: float = 1.0
    mattress_thickness: float = 0.08
    mattress_density: float = 20.0
    mattress_stiffness: float = 5.5e5
    mattress_damping: float = 5.0e4
    mattress_tile_pitch: float = 0.05
    mattress_fine_half_width: float = 0.25
    mattress_friction: float = 0.8
    # mixed course: patch lengths drawn uniformly in [min, max]
    mixed_patch_min: float = 1.0
    mixed_patch_max: float = 1.5

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_choice(owner, "name", self.name, TERRAINS)
        check_choice(owner, "condim", self.condim, (1, 3, 4, 6))
        for f in fields(self):
            if f.name in _RANGES:
                lo, hi, unit = _RANGES[f.name]
                check_range(owner, f.name, getattr(self, f.name), lo, hi, unit)
        check_range(owner, "mixed_patch_max", self.mixed_patch_max, self.mixed_patch_min, 5.0, "m")
        check_range(owner, "mattress_width", self.mattress_width, 0.3, 2.0 * self.half_width, "m")

    @classmethod
    def default(cls, name: str) -> TerrainConfig:
        """The defaults of terrain ``name`` (one of ``TERRAINS``)."""
        return cls(name=name)


@dataclass(frozen=True)
class Patch:
    """One stretch of ground along +x, spanning |y| <= TerrainInfo.half_width."""

    kind: str
    """"pad", "rough", "gravel", "grass", "mattress" or "end_pad"."""
    x_min: float
    x_max: float
    friction: float


@dataclass(frozen=True)
class _Surface:
    """A rectangle of the rest (undeformed) ground surface: constant height or a heightfield grid."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    z: float = 0.0
    grid: np.ndarray | None = None
    """Heights (nrow along y, ncol along x) at the grid nodes, m, exactly as MuJoCo stores them."""

    def heights(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        if self.grid is None:
            return np.full(x.shape, self.z)
        nrow, ncol = self.grid.shape
        u = (x - self.x_min) / (self.x_max - self.x_min) * (ncol - 1)
        v = (y - self.y_min) / (self.y_max - self.y_min) * (nrow - 1)
        i = np.clip(np.floor(u).astype(int), 0, ncol - 2)
        j = np.clip(np.floor(v).astype(int), 0, nrow - 2)
        fx, fy = u - i, v - j
        g = self.grid
        h00, h10, h01, h11 = g[j, i], g[j, i + 1], g[j + 1, i], g[j + 1, i + 1]
        # MuJoCo splits each cell along the (i, j) -> (i + 1, j + 1) diagonal.
        lower = (1 - fx) * h00 + (fx - fy) * h10 + fy * h11
        upper = (1 - fy) * h00 + (fy - fx) * h01 + fx * h11
        return np.where(fx >= fy, lower, upper)


@dataclass(frozen=True)
class TerrainInfo:
    """What ``add_terrain`` built. For evaluation and tests only: the controller never uses it."""

    name: str
    seed: int
    patches: tuple[Patch, ...]
    """Ground patches along +x, in order (empty for flat and mattress, whose floor is the z = 0 plane)."""
    half_width: float
    """|y| extent of the patches, m."""
    outside_z: float
    """Height of the plane outside the patches, m."""
    mattress_boxes: tuple[tuple[float, float, float, float, float], ...]
    """Each mattress as (x_min, x_max, y_min, y_max, top z at rest), m."""
    mattress_joints: tuple[str, ...]
    """Names of the tiles' slide joints (qpos = tile displacement along z, m; negative = compressed)."""
    geom_names: tuple[str, ...]
    """Names of every terrain geom."""
    _surfaces: tuple[_Surface, ...] = field(repr=False, default=())

    def patch_at(self, x: float) -> str:
        """Kind of the patch that contains world ``x`` (m), or ``"outside"``."""
        return next((p.kind for p in self.patches if p.x_min <= x < p.x_max), "outside")

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Rest height of the top surface at world (x, y), m (mattresses undeformed). Vectorized."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        z = np.full(x.shape, self.outside_z)
        for s in self._surfaces:
            inside = (x >= s.x_min) & (x <= s.x_max) & (y >= s.y_min) & (y <= s.y_max)
            if inside.any():
                z[inside] = s.heights(x[inside], y[inside])
        return z


def _geom_contact(g: mujoco.MjsGeom, friction: float, condim: int) -> None:
    g.contype, g.conaffinity, g.priority, g.condim = 0, 1, 1, condim
    g.friction = [friction, *_FRICTION_SPIN_ROLL]


class _Builder:
    """Adds terrain elements to a spec and records what it added."""

    def __init__(self, spec: mujoco.MjSpec, cfg: TerrainConfig) -> None:
        self.spec, self.cfg = spec, cfg
        self.geoms: list[str] = []
        self.joints: list[str] = []
        self.surfaces: list[_Surface] = []
        self.patches: list[Patch] = []
        self.mattresses: list[tuple[float, float, float, float, float]] = []

    def _name(self, what: str) -> str:
        return f"{PREFIX}{what}"

    def plane(self, z: float) -> None:
        g = self.spec.worldbody.add_geom(
            name=self._name("plane"), type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], pos=[0, 0, z],
            rgba=[0.55, 0.55, 0.55, 1])
        _geom_contact(g, self.cfg.flat_friction, self.cfg.condim)
        self.geoms.append(g.name)

    def flat_box(self, kind: str, x_min: float, x_max: float, friction: float | None = None) -> None:
        """A flat patch, top at z = 0, reaching down to the outside plane. ``friction`` is what the patch
        records (the mattress's for a mattress patch); the box itself has the flat friction."""
        hw, depth = self.cfg.half_width, -OUTSIDE_Z
        g = self.spec.worldbody.add_geom(
            name=self._name(f"{len(self.patches)}_{kind}"), type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(x_max - x_min) / 2, hw, depth / 2], pos=[(x_min + x_max) / 2, 0, -depth / 2],
            rgba=[0.6, 0.6, 0.6, 1])
        _geom_contact(g, self.cfg.flat_friction, self.cfg.condim)
        self.geoms.append(g.name)
        self.surfaces.append(_Surface(x_min, x_max, -hw, hw, 0.0))
        friction = self.cfg.flat_friction if friction is None else friction
        self.patches.append(Patch(kind, x_min, x_max, friction))

    def heightfield(self, kind: str, x_min: float, x_max: float, rng: np.random.Generator) -> None:
        """A rough, gravel or grass patch: a heightfield ramped to z = 0 at both ends."""
        cfg, hw = self.cfg, self.cfg.half_width
        length = x_max - x_min
        heights = _patch_heights(kind, cfg, rng, length, 2 * hw)
        x_nodes = np.linspace(0.0, length, heights.shape[1])
        b = cfg.blend_length
        heights = heights * (_ramp(x_nodes / b) * _ramp((length - x_nodes) / b))[None, :]
        h_min, h_max = float(heights.min()), float(heights.max())
        span = max(h_max - h_min, 1e-6)
        data = ((heights - h_min) / span).astype(np.float32)
        name = self._name(f"{len(self.patches)}_{kind}")
        self.spec.add_hfield(name=name, size=[length / 2, hw, span, h_min - OUTSIDE_Z],
                             nrow=data.shape[0], ncol=data.shape[1], userdata=data.ravel().tolist())
        g = self.spec.worldbody.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name,
            pos=[(x_min + x_max) / 2, 0, h_min], rgba=_RGBA[kind])
        friction = getattr(cfg, f"{kind}_friction")
        _geom_contact(g, friction, cfg.condim)
        if kind == "grass":
            g.solref = [cfg.grass_timeconst, cfg.grass_dampratio]
            g.solimp = [0.5, 0.95, cfg.grass_soft_width, 0.5, 2.0]
        self.geoms.append(name)
        grid = h_min + span * data.astype(np.float64)
        self.surfaces.append(_Surface(x_min, x_max, -hw, hw, grid=grid))
        self.patches.append(Patch(kind, x_min, x_max, friction))

    def mattress(self, x_min: float, x_max: float, tag: str) -> None:
        """Foam tiles over [x_min, x_max] x |y| <= width / 2: each a flat-topped box on a vertical slide
        joint whose spring and damper are the foam's stiffness and damping per unit area times the tile's
        area (a discretized Winkler foundation). Tiles are ``mattress_tile_pitch`` squares within
        |y| <= ``mattress_fine_half_width`` (where the feet walk) and squares as wide as the rest of the
        mattress outside it (idle tiles cost about 0.25 µs per mj_step each)."""
        cfg, spec = self.cfg, self.spec
        thick, half_w = cfg.mattress_thickness, cfg.mattress_width / 2
        fine = min(cfg.mattress_fine_half_width, half_w)
        n_fine = max(1, round(2 * fine / cfg.mattress_tile_pitch))
        edges = [-fine + 2 * fine * j / n_fine for j in range(n_fine + 1)]
        columns = [(edges[j], edges[j + 1]) for j in range(n_fine)]
        if half_w - fine > 1e-9:
            columns = [(-half_w, -fine), *columns, (fine, half_w)]
        dt = spec.option.timestep
        gravity = -float(spec.option.gravity[2])
        for iy, (y0, y1) in enumerate(columns):
            py = y1 - y0
            nx = max(1, round((x_max - x_min) / (py if py > 1.5 * cfg.mattress_tile_pitch else
                                                 cfg.mattress_tile_pitch)))
            px = (x_max - x_min) / nx
            area = px * py
            k = cfg.mattress_stiffness * area
            c = cfg.mattress_damping * area
            mass = cfg.mattress_density * area * thick
            armature = max(0.0, k * (dt / _TILE_OMEGA_DT) ** 2 - mass, dt * c / _TILE_DAMPING_STEP - mass)
            half = [(px - _TILE_GAP) / 2, (py - _TILE_GAP) / 2, thick / 2]
            inertia = [mass / 3 * (half[1] ** 2 + half[2] ** 2), mass / 3 * (half[0] ** 2 + half[2] ** 2),
                       mass / 3 * (half[0] ** 2 + half[1] ** 2)]
            for ix in range(nx):
                name = self._name(f"{tag}_{ix}_{iy}")
                # explicit inertia: robot MJCFs may compile with inertiafromgeom="false"
                body = spec.worldbody.add_body(
                    name=name, pos=[x_min + (ix + 0.5) * px, (y0 + y1) / 2, thick / 2],
                    mass=mass, inertia=inertia, explicitinertial=True)
                j = body.add_joint(
                    name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], stiffness=k, damping=c,
                    armature=armature, springref=mass * gravity / k)  # the spring carries the tile at qpos 0
                g = body.add_geom(
                    name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half,
                    rgba=[0.2, 0.35, 0.75, 1] if (ix + iy) % 2 else [0.25, 0.4, 0.8, 1])
                _geom_contact(g, cfg.mattress_friction, cfg.condim)
                # Near-rigid, overdamped tile/sole contact: the compliance is the tile's spring. MuJoCo
                # scales contact stiffness by the light tile's mass, so default solref/solimp would let the
                # sole sink through; with dampratio 1 the sole chatters on the tiles at 1/(2 dt).
                g.solref = [2.0 * dt, 2.0]
                g.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]
                self.joints.append(j.name)
                self.geoms.append(g.name)
        box = (x_min, x_max, -half_w, half_w, thick)
        self.mattresses.append(box)
        self.surfaces.append(_Surface(*box[:4], z=thick))


def _grid_shape(length: float, width: float, spacing: float) -> tuple[int, int]:
    """(nrow, ncol) of a grid over width x length whose spacing is as close to ``spacing`` as fits."""
    return max(2, round(width / spacing) + 1), max(2, round(length / spacing) + 1)


def _patch_heights(
    kind: str, cfg: TerrainConfig, rng: np.random.Generator, length: float, width: float
) -> np.ndarray:
    """Heights (nrow along y, ncol along x) of a rough, gravel or grass patch before blending, m."""
    amplitude = getattr(cfg, f"{kind}_amplitude")
    if kind == "gravel":
        shape = _grid_shape(length, width, cfg.gravel_wavelength / 4.0)
        return rng.uniform(-amplitude, amplitude, size=shape)
    ell = getattr(cfg, f"{kind}_correlation_length")
    spacing = float(np.clip(ell / 6.0, _HFIELD_MIN_SPACING, 0.05))
    shape = _grid_shape(length, width, spacing)
    # White noise through a Gaussian kernel of std ell/2 has autocorrelation exp(-r^2/ell^2); the margin
    # keeps the wrapped filter's seam out of the patch.
    sigma = ell / 2.0 / spacing
    margin = math.ceil(4.0 * sigma) + 1
    noise = rng.standard_normal((shape[0] + 2 * margin, shape[1] + 2 * margin))
    f = gaussian_filter(noise, sigma, mode="wrap")[margin:-margin, margin:-margin]
    f -= f.mean()
    return f * (amplitude / np.abs(f).max())


def _mixed_layout(cfg: TerrainConfig, rng: np.random.Generator) -> list[tuple[str, float]]:
    """Seeded (kind, length) patches: shuffled rounds of PATCH_KINDS, no kind twice in a row, until the
    course covers cfg.length."""
    layout: list[tuple[str, float]] = []
    total = 0.0
    pool: list[str] = []
    while total < cfg.length:
        if not pool:
            pool = [str(k) for k in rng.permutation(PATCH_KINDS)]
            if layout and pool[0] == layout[-1][0]:
                pool[0], pool[1] = pool[1], pool[0]
        length = float(rng.uniform(cfg.mixed_patch_min, cfg.mixed_patch_max))
        layout.append((pool.pop(0), length))
        total += length
    return layout


def add_terrain(spec: mujoco.MjSpec, cfg: TerrainConfig, seed: int) -> TerrainInfo:
    """Add terrain ``cfg.name`` to ``spec`` (geoms, heightfield assets, mattress tile bodies), seeded by
    ``seed`` (same seed and config, same terrain). Call once per spec, then ``spec.compile()``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"add_terrain seed = {seed!r}: must be an integer >= 0")
    b = _Builder(spec, cfg)
    if cfg.name in ("flat", "mattress"):
        b.plane(0.0)
        if cfg.name == "mattress":
            b.mattress(cfg.mattress_start, cfg.mattress_start + cfg.mattress_length, "mattress")
        outside_z = 0.0
    else:
        b.plane(OUTSIDE_Z)
        outside_z = OUTSIDE_Z
        b.flat_box("pad", cfg.pad_start, cfg.pad_end)
        if cfg.name == "mixed":
            layout = _mixed_layout(cfg, np.random.default_rng((seed, 0)))
        else:
            layout = [(cfg.name, cfg.length)]
        x = cfg.pad_end
        for index, (kind, length) in enumerate(layout, start=1):
            if kind == "mattress":
                b.flat_box("mattress", x, x + length, cfg.mattress_friction)
                b.mattress(x, x + length, f"{len(b.patches) - 1}_tile")
            else:
                b.heightfield(kind, x, x + length, np.random.default_rng((seed, index)))
            x += length
        b.flat_box("end_pad", x, x + END_PAD)
    return TerrainInfo(
        name=cfg.name, seed=int(seed), patches=tuple(b.patches), half_width=cfg.half_width,
        outside_z=outside_z, mattress_boxes=tuple(b.mattresses), mattress_joints=tuple(b.joints),
        geom_names=tuple(b.geoms), _surfaces=tuple(b.surfaces))


def stand_in_spec(
    mass: float = TOTAL_MASS, sole: tuple[float, float] = (FOOT_LENGTH, FOOT_WIDTH), x: float = 0.0
) -> mujoco.MjSpec:
    """Stand-in for the robot until its MJCF exists: a free box body "stand_in" of the sole's size, 5 cm
    tall, of the robot's mass (the robot on one foot), contype=1 conaffinity=0, dt 1 ms, implicitfast.
    Its centre starts at world (x, 0, 0.5) m; place it with ``data.qpos[:3]``."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.001
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    body = spec.worldbody.add_body(name="stand_in", pos=[x, 0.0, 0.5])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[sole[0] / 2, sole[1] / 2, 0.025], mass=mass,
                  contype=1, conaffinity=0)
    return spec


def settle_stand_in(
    cfg: TerrainConfig, seed: int, x: float, y: float = 0.0, seconds: float = 1.5,
    build: Callable[[], mujoco.MjSpec] = stand_in_spec,
) -> tuple[mujoco.MjModel, mujoco.MjData, TerrainInfo]:
    """Drop the stand-in level onto the terrain at (x, y) from 0.5 mm above its rest surface and let it
    settle for ``seconds``. Returns the model, data and terrain info."""
    spec = build()
    info = add_terrain(spec, cfg, seed)
    model = spec.compile()
    data = mujoco.MjData(model)
    half = model.geom_size[model.body_geomadr[model.body("stand_in").id], :]
    sole_x, sole_y = np.meshgrid(x + np.linspace(-half[0], half[0], 45),
                                 y + np.linspace(-half[1], half[1], 25))
    top = float(np.max(info.height_at(sole_x, sole_y)))
    data.qpos[:3] = [x, y, top + half[2] + 5e-4]
    mujoco.mj_forward(model, data)
    mujoco.mj_step(model, data, nstep=round(seconds / model.opt.timestep))
    return model, data, info


def step_time_us(model: mujoco.MjModel, data: mujoco.MjData, steps: int = 3000) -> float:
    """Median wall time of one ``mj_step``, microseconds."""
    times = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter()
        mujoco.mj_step(model, data)
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def _main() -> None:
    """``python -m toro_gym.terrain``: median µs per mj_step with the stand-in resting on each terrain, the
    mattress's one-foot sink over a tile pitch of positions, and the grass's soft-contact sink."""
    for name in TERRAINS:
        model, data, _ = settle_stand_in(TerrainConfig.default(name), 0, 2.0)
        us = step_time_us(model, data)
        print(f"{name:9s} {us:7.1f} us/mj_step  nv={model.nv:4d} ngeom={model.ngeom:4d}")
    cfg = TerrainConfig.default("mattress")
    sinks = []
    for dx in np.linspace(0.0, cfg.mattress_tile_pitch, 5, endpoint=False):
        for dy in np.linspace(0.0, cfg.mattress_tile_pitch, 5, endpoint=False):
            model, data, _ = settle_stand_in(cfg, 0, 2.0 + dx, dy, seconds=3.0)
            sinks.append(cfg.mattress_thickness - (data.qpos[2] - 0.025))
    print(f"mattress one-foot sink over 25 positions: mean {1e3 * np.mean(sinks):.1f} mm, "
          f"range [{1e3 * np.min(sinks):.1f}, {1e3 * np.max(sinks):.1f}] mm")
    flat_grass = replace(TerrainConfig.default("grass"), grass_amplitude=0.0)
    model, data, _ = settle_stand_in(flat_grass, 0, 2.0, seconds=3.0)
    print(f"grass soft-contact sink (amplitude 0): {1e3 * -(data.qpos[2] - 0.025):.1f} mm")


if __name__ == "__main__":
    _main()


__all__ = [
    "END_PAD", "OUTSIDE_Z", "PATCH_KINDS", "PREFIX", "TERRAINS", "Patch", "TerrainConfig", "TerrainInfo",
    "add_terrain", "settle_stand_in", "stand_in_spec", "step_time_us",
]
