"""The terrain suite (``toro_gym.terrain``).

Ground truths: the compiled MuJoCo model itself (vertical ``mj_ray`` casts give the surface the robot
touches; ``hfield_data`` gives the stored heights), closed-form statistics of the height generators
(a Gaussian field's autocorrelation exp(-r^2/l^2); i.i.d. uniform heights: std A/sqrt(3), upward zero
crossings every 4 samples), Newton's third law for the mattress (the tile springs carry the weight) and a
Winkler foundation's linearity (sink proportional to load on a fixed set of tiles). The stand-in is the
free sole-sized box of the robot's mass (``stand_in_spec``).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toro_gym.constants import GRAVITY, TOTAL_MASS
from toro_gym.terrain import (
    PATCH_KINDS,
    PREFIX,
    TERRAINS,
    TerrainConfig,
    add_terrain,
    settle_stand_in,
    stand_in_spec,
)

HEIGHTFIELD_KINDS = ("rough", "gravel", "grass")
WEIGHT = TOTAL_MASS * GRAVITY


def bare(cfg: TerrainConfig, seed: int = 0):
    """The terrain alone, compiled (1 ms timestep like the robot MJCF)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.001
    info = add_terrain(spec, cfg, seed)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, info


def ray_z(model, data, x, y) -> np.ndarray:
    """Height of the first surface a vertical ray from z = 1 m meets at each (x, y), m."""
    geomid = np.zeros(1, np.int32)
    out = np.empty(np.size(x))
    for i, (xi, yi) in enumerate(zip(np.ravel(x), np.ravel(y), strict=True)):
        dist = mujoco.mj_ray(model, data, np.array([xi, yi, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1,
                             geomid)
        out[i] = 1.0 - dist if dist >= 0 else np.nan
    return out


def stored_heights(model, info, kind: str) -> tuple[np.ndarray, float, float]:
    """World heights at the grid nodes of the first ``kind`` heightfield (nrow along y, ncol along x),
    read from the compiled model, and its node spacings (dx, dy)."""
    index = next(i for i, p in enumerate(info.patches) if p.kind == kind)
    g = model.geom(f"{PREFIX}{index}_{kind}")
    h = model.hfield(f"{PREFIX}{index}_{kind}")
    nrow, ncol = int(h.nrow[0]), int(h.ncol[0])
    data = model.hfield_data[h.adr[0] : h.adr[0] + nrow * ncol].reshape(nrow, ncol)
    heights = g.pos[2] + h.size[2] * data.astype(float)
    return heights, 2 * h.size[0] / (ncol - 1), 2 * h.size[1] / (nrow - 1)


def interior(heights: np.ndarray, dx: float, cfg: TerrainConfig) -> np.ndarray:
    """Columns beyond the blend ramps at both patch ends."""
    skip = math.ceil(cfg.blend_length / dx) + 1
    return heights[:, skip:-skip]


def autocorrelation(h: np.ndarray, lag: float, spacing: float, axis: int) -> float:
    """Sample autocorrelation of ``h`` along ``axis`` at distance ``lag`` (linear in the lag index)."""
    h = h - h.mean()
    var = np.mean(h * h)

    def at(k: int) -> float:
        a = np.take(h, range(h.shape[axis] - k), axis=axis)
        b = np.take(h, range(k, h.shape[axis]), axis=axis)
        return float(np.mean(a * b) / var)

    k = lag / spacing
    k0 = int(np.floor(k))
    return at(k0) + (k - k0) * (at(k0 + 1) - at(k0))


# --- configuration -------------------------------------------------------------------------------------


def test_defaults_exist_for_every_terrain():
    for name in TERRAINS:
        assert TerrainConfig.default(name).name == name


RANGED = {
    f.name: f
    for f in dataclasses.fields(TerrainConfig)
    if f.type in ("float", float) and f.name not in ("mixed_patch_max",)
}


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(RANGED)), above=st.booleans(), excess=st.floats(1e-3, 1e3))
def test_out_of_range_value_names_the_field_and_its_range(name, above, excess):
    from toro_gym.terrain import _RANGES

    lo, hi, _ = _RANGES[name]
    bad = hi + excess if above else lo - excess
    with pytest.raises(ValueError, match=rf"TerrainConfig\.{name} = .*must be in \["):
        dataclasses.replace(TerrainConfig(), **{name: bad})
    dataclasses.replace(TerrainConfig(), **{name: lo})  # the range is closed


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"name": "lava"}, "name"),
        ({"condim": 2}, "condim"),
        ({"rough_amplitude": float("nan")}, "rough_amplitude"),
        ({"mattress_stiffness": True}, "mattress_stiffness"),
        ({"mixed_patch_min": 1.2, "mixed_patch_max": 1.1}, "mixed_patch_max"),
        ({"half_width": 1.0, "mattress_width": 2.5}, "mattress_width"),
    ],
)
def test_invalid_values_raise(changes, field):
    with pytest.raises(ValueError, match=rf"TerrainConfig\.{field} ="):
        TerrainConfig(**changes)


def test_negative_seed_rejected():
    with pytest.raises(ValueError, match="seed"):
        add_terrain(mujoco.MjSpec(), TerrainConfig.default("rough"), -1)


# --- every terrain ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TERRAINS)
def test_terrain_builds_loads_and_carries_the_stand_in(name):
    model, data, info = settle_stand_in(TerrainConfig.default(name), 0, x=2.0, seconds=1.0)
    mujoco.mj_step(model, data, nstep=200)
    assert all(data.warning[w].number == 0 for w in range(len(data.warning)))
    assert np.all(np.isfinite(data.qpos))
    assert np.linalg.norm(data.qvel[:3]) < 0.05  # at rest
    terrain_geoms = {model.geom(n).id for n in info.geom_names}
    touching = [c for c in data.contact[: data.ncon] if {c.geom[0], c.geom[1]} & terrain_geoms]
    assert touching, "the stand-in rests on terrain geoms"
    # bottom of the box between the deepest allowed sink and the highest surface point under it
    xs, ys = np.meshgrid(2.0 + np.linspace(-0.11, 0.11, 23), np.linspace(-0.06, 0.06, 13))
    top = info.height_at(xs, ys).max()
    bottom = data.qpos[2] - 0.025
    assert top - 0.08 <= bottom <= top + 2e-3


@pytest.mark.parametrize("name", TERRAINS)
def test_terrain_geoms_collide_only_with_the_robot(name):
    model, data, info = bare(TerrainConfig.default(name))
    ids = [model.geom(n).id for n in info.geom_names]
    assert len(ids) == model.ngeom  # everything in the bare model is terrain and named in info
    assert np.all(model.geom_contype[ids] == 0)
    assert np.all(model.geom_conaffinity[ids] == 1)
    assert np.all(model.geom_priority[ids] == 1)
    mujoco.mj_step(model, data, nstep=20)
    assert data.ncon == 0  # mattress tiles never touch the floor or each other


@pytest.mark.parametrize("name", ("rough", "gravel", "grass", "mixed"))
def test_same_seed_same_terrain(name):
    cfg = TerrainConfig.default(name)
    m1, _, i1 = bare(cfg, 3)
    m2, _, i2 = bare(cfg, 3)
    m3, _, _ = bare(cfg, 4)
    assert np.array_equal(m1.hfield_data, m2.hfield_data)
    assert np.array_equal(m1.geom_pos, m2.geom_pos) and np.array_equal(m1.body_pos, m2.body_pos)
    assert i1.patches == i2.patches
    assert m1.hfield_data.shape != m3.hfield_data.shape or not np.array_equal(m1.hfield_data, m3.hfield_data)


@pytest.mark.parametrize("name", ("flat", "rough", "gravel", "grass", "mixed"))
def test_height_at_matches_the_simulated_surface(name):
    cfg = TerrainConfig.default(name)
    model, data, info = bare(cfg, 5)
    rng = np.random.default_rng(0)
    x_max = info.patches[-1].x_max if info.patches else 8.0
    x = rng.uniform(cfg.pad_start, x_max, 3000)
    y = rng.uniform(-0.95 * cfg.half_width, 0.95 * cfg.half_width, 3000)
    off_mattress = np.ones(x.shape, bool)
    for x0, x1, y0, y1, _ in info.mattress_boxes:  # tile tops are checked in the mattress tests
        off_mattress &= ~((x > x0 - 0.01) & (x < x1 + 0.01) & (y > y0 - 0.01) & (y < y1 + 0.01))
    x, y = x[off_mattress], y[off_mattress]
    np.testing.assert_allclose(info.height_at(x, y), ray_z(model, data, x, y), atol=2e-6)


@pytest.mark.parametrize("name", ("rough", "gravel", "grass", "mixed"))
def test_start_pad_is_flat_and_the_terrain_blends_in(name):
    cfg = TerrainConfig.default(name)
    model, data, info = bare(cfg, 1)
    xs, ys = np.meshgrid(np.linspace(-0.5, 0.6, 23), np.linspace(-0.5, 0.5, 11))
    np.testing.assert_allclose(ray_z(model, data, xs, ys), 0.0, atol=1e-9)
    if info.patches[1].kind == "mattress":
        return  # the mattress is a deliberate 8 cm step
    for y in np.linspace(-0.9, 0.9, 7):
        x = cfg.pad_end + np.linspace(-0.01, 0.03, 41)  # 1 mm apart across the pad's end
        z = ray_z(model, data, x, np.full(x.shape, y))
        assert np.max(np.abs(z)) < 1e-3
        assert np.max(np.abs(np.diff(z))) < 1e-4


# --- height statistics -----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ("rough", "grass"))
def test_gaussian_field_statistics(kind):
    ell, amplitude = 0.2, 0.02
    cfg = TerrainConfig(name=kind, length=12.0, half_width=2.0, **{f"{kind}_correlation_length": ell,
                                                                   f"{kind}_amplitude": amplitude})
    model, _, info = bare(cfg, 11)
    heights, dx, dy = stored_heights(model, info, kind)
    h = interior(heights, dx, cfg)
    assert abs(np.abs(h).max() - amplitude) < 1e-3 * amplitude  # peak amplitude
    assert abs(h.mean()) < 0.05 * amplitude
    for axis, spacing in ((1, dx), (0, dy)):
        assert autocorrelation(h, ell, spacing, axis) == pytest.approx(math.exp(-1.0), abs=0.06)
        assert autocorrelation(h, ell / 2, spacing, axis) == pytest.approx(math.exp(-0.25), abs=0.06)
        assert autocorrelation(h, 2 * ell, spacing, axis) == pytest.approx(math.exp(-4.0), abs=0.06)


def test_gravel_statistics():
    wavelength, amplitude = 0.1, 0.015
    cfg = TerrainConfig(name="gravel", length=12.0, half_width=2.0, gravel_wavelength=wavelength,
                        gravel_amplitude=amplitude)
    model, _, info = bare(cfg, 2)
    heights, dx, dy = stored_heights(model, info, "gravel")
    h = interior(heights, dx, cfg)
    assert dx == pytest.approx(wavelength / 4) and dy == pytest.approx(wavelength / 4)
    assert np.abs(h).max() <= amplitude * (1 + 1e-6)
    assert h.std() == pytest.approx(amplitude / math.sqrt(3), rel=0.03)  # uniform on [-A, A]
    assert abs(autocorrelation(h, dx, dx, 1)) < 0.03 and abs(autocorrelation(h, dy, dy, 0)) < 0.03
    ups = np.count_nonzero((h[:, :-1] < 0) & (h[:, 1:] > 0))
    mean_spacing = h.shape[0] * (h.shape[1] - 1) * dx / ups
    assert mean_spacing == pytest.approx(wavelength, rel=0.03)


# --- mixed course ------------------------------------------------------------------------------------------


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_mixed_course_layout(seed):
    cfg = TerrainConfig.default("mixed")
    spec = mujoco.MjSpec()
    info = add_terrain(spec, cfg, seed)
    kinds = [p.kind for p in info.patches]
    assert kinds[0] == "pad" and kinds[-1] == "end_pad"
    middle = info.patches[1:-1]
    assert {p.kind for p in middle} == set(PATCH_KINDS)
    assert all(a.kind != b.kind for a, b in zip(middle, middle[1:], strict=False))
    assert all(cfg.mixed_patch_min <= p.x_max - p.x_min <= cfg.mixed_patch_max for p in middle)
    assert all(a.x_max == b.x_min for a, b in zip(info.patches, info.patches[1:], strict=False))
    assert middle[0].x_min == cfg.pad_end and middle[-1].x_max - cfg.pad_end >= cfg.length
    # patch_at: each patch owns [x_min, x_max); before the first and after the last is outside
    assert [info.patch_at(p.x_min) for p in info.patches] == kinds
    assert info.patch_at(info.patches[0].x_min - 1e-6) == "outside"
    assert info.patch_at(info.patches[-1].x_max) == "outside"


def test_mixed_order_depends_on_the_seed():
    orders = {tuple(p.kind for p in add_terrain(mujoco.MjSpec(), TerrainConfig.default("mixed"), s).patches)
              for s in range(6)}
    assert len(orders) > 1


# --- mattress ----------------------------------------------------------------------------------------------


def test_mattress_geometry_and_foam_totals():
    cfg = TerrainConfig.default("mattress")
    model, data, info = bare(cfg)
    (x0, x1, y0, y1, top), = info.mattress_boxes
    assert (x0, x1, y0, y1, top) == (1.0, 3.0, -0.5, 0.5, 0.08)
    tiles = [model.joint(n) for n in info.mattress_joints]
    bodies = [int(j.bodyid[0]) for j in tiles]
    centres = data.xpos[bodies]
    np.testing.assert_allclose(ray_z(model, data, centres[:, 0], centres[:, 1]), 0.08, atol=1e-9)
    outside_x = np.array([0.99, 3.01, 2.0, 2.0])
    outside_y = np.array([0.0, 0.0, 0.51, -0.51])
    np.testing.assert_allclose(ray_z(model, data, outside_x, outside_y), 0.0, atol=1e-9)
    area = cfg.mattress_length * cfg.mattress_width
    assert sum(j.stiffness[0] for j in tiles) == pytest.approx(cfg.mattress_stiffness * area, rel=1e-9)
    assert sum(model.dof_damping[j.dofadr[0]] for j in tiles) == pytest.approx(
        cfg.mattress_damping * area, rel=1e-9)
    foam_mass = cfg.mattress_density * area * cfg.mattress_thickness
    assert model.body_mass[bodies].sum() == pytest.approx(foam_mass, rel=1e-9)
    mujoco.mj_step(model, data, nstep=500)  # unloaded tiles stay at rest (their springs carry them)
    assert np.abs(data.qpos).max() < 1e-9


def _tile_spring_force(model, data, info) -> float:
    """Upward force of all tile springs beyond carrying the tiles themselves, N."""
    total = 0.0
    for n in info.mattress_joints:
        j = model.joint(n)
        q = data.qpos[j.qposadr[0]]
        total += j.stiffness[0] * (model.qpos_spring[j.qposadr[0]] - q)
        total -= model.body_mass[j.bodyid[0]] * GRAVITY
    return total


@pytest.mark.parametrize("x, y, in_band", [(2.0, 0.0, True), (1.513, 0.021, True), (2.537, -0.113, True),
                                           (2.3, 0.37, False)])
def test_mattress_one_foot_sink_in_band_and_carried_by_the_foam(x, y, in_band):
    cfg = TerrainConfig.default("mattress")
    model, data, info = settle_stand_in(cfg, 0, x, y, seconds=2.5)
    sink = cfg.mattress_thickness - (data.qpos[2] - 0.025)
    if in_band:  # the sole within |y| <= mattress_fine_half_width: the documented band (docs/terrain.md)
        assert 0.02 <= sink <= 0.06
    else:  # coarse outer tiles: stiffer under a sole, still compliant
        assert 0.005 <= sink < 0.06
    assert _tile_spring_force(model, data, info) == pytest.approx(WEIGHT, rel=0.01)
    floor = model.geom(f"{PREFIX}plane").id
    assert all(floor not in (c.geom[0], c.geom[1]) for c in data.contact[: data.ncon])


def test_mattress_sink_is_proportional_to_load():
    cfg = TerrainConfig.default("mattress")
    model, data, _ = settle_stand_in(cfg, 0, 2.0, seconds=2.5)
    sink = cfg.mattress_thickness - (data.qpos[2] - 0.025)
    data.xfrc_applied[model.body("stand_in").id, 2] = -0.5 * WEIGHT
    mujoco.mj_step(model, data, nstep=2500)
    sink_loaded = cfg.mattress_thickness - (data.qpos[2] - 0.025)
    assert sink_loaded / sink == pytest.approx(1.5, rel=0.01)


def test_stand_in_matches_the_brief():
    model = stand_in_spec().compile()
    assert model.opt.timestep == 0.001 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.body("stand_in").mass[0] == pytest.approx(TOTAL_MASS)
    assert np.allclose(model.geom_size[0], [0.11, 0.06, 0.025])
    assert (model.geom_contype[0], model.geom_conaffinity[0]) == (1, 0)


# --- with the robot ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TERRAINS)
def test_terrain_loads_with_the_robot(name):
    robot = pytest.importorskip("toro_gym.robot")
    model = robot.load_mujoco_model(TerrainConfig.default(name), 0)
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE  # robot joints come before the tiles
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    mujoco.mj_forward(model, data)
    soles = np.array([data.site(s).xpos for s in ("left_sole", "right_sole")])
    assert np.all(np.abs(soles[:, 2]) < 5e-3)  # the standing keyframe stands on the start pad
    mujoco.mj_step(model, data, nstep=20)
    assert all(data.warning[w].number == 0 for w in range(len(data.warning)))
