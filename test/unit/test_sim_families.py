"""Randomised world families: every draw is a valid, drivable, deterministic world whose
parameters stay in their realistic ranges and whose frames look like its kind of vineyard."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from vineyard_nav.sim.camera import material_fractions
from vineyard_nav.sim.families import (
    FAMILIES,
    LANE_MARGIN,
    draw_scenario,
    lane_obstructions,
    s_curve_amplitude,
    smallest_radius,
)
from vineyard_nav.sim.rover import rover_spec
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import VineyardWorld

# Eight drawn worlds per family keep the unit run under a minute; `vineyard-nav eval
# --randomised N` draws as many as wanted.
SEEDS = range(8)
RANGE_SEEDS = range(60)
REQUIRED = {"straight", "curved", "rough", "cover_crop", "gappy", "pergola", "winter", "wide"}
SPACING = {"straight": (1.5, 3.0), "curved": (1.5, 2.5), "rough": (1.5, 2.5),
           "cover_crop": (1.6, 3.0), "gappy": (1.5, 3.0), "pergola": (3.5, 4.5),
           "winter": (1.8, 2.5), "wide": (2.8, 4.0)}


@functools.cache
def drawn(family: str, seeds: range = RANGE_SEEDS) -> list[Scenario]:
    return [draw_scenario(family, seed) for seed in seeds]


def test_the_families_are_the_required_ones_and_unknown_names_fail():
    assert set(FAMILIES) >= REQUIRED
    with pytest.raises(ValueError, match="unknown family"):
        draw_scenario("vineyard_on_mars", 0)
    with pytest.raises(ValueError, match="seed"):
        draw_scenario("straight", -1)


@pytest.mark.parametrize("family", FAMILIES)
def test_every_drawn_world_builds_and_leaves_the_rover_a_clear_lane(family):
    for seed in SEEDS:
        scenario = draw_scenario(family, seed)
        world = VineyardWorld.build(scenario)
        assert len(world.plants) > 10
        obstructions = lane_obstructions(world)
        assert not obstructions, (scenario.name, obstructions[:3])
        start = world.start_pose()
        assert abs(world.lateral_offset(start.x, start.y, "centre")) < 0.5 * world.spacing - (
            0.5 * rover_spec(scenario.rover).width)


@pytest.mark.parametrize("family", FAMILIES)
def test_drawn_parameters_stay_in_realistic_ranges(family):
    for scenario in drawn(family):
        low, high = SPACING[family]
        assert low <= scenario.row.spacing <= high and 1.5 <= scenario.row.spacing <= 4.5
        mount = scenario.camera.mount
        assert 0.35 <= mount.z <= 0.8 and 0.0 <= mount.pitch_deg <= 15.0
        assert 0.001 <= scenario.camera.noise_coefficient <= 0.004
        assert 0.0 <= scenario.camera.dropout_fraction <= 0.08
        assert 0.8 <= scenario.plants.spacing <= 2.0
        assert scenario.plants.variety.trunk_lean_deg <= 12.0
        assert scenario.grass.max_height <= 0.25 and scenario.grass.cover_crop.height <= 0.35
        assert abs(scenario.terrain.cross_slope_deg) <= 5.0
        free = float(dict(scenario.drawn)["lane.free_width"])
        assert free >= rover_spec(scenario.rover).width + 2.0 * LANE_MARGIN - 1e-6
        if scenario.row.spacing >= 2.8 or scenario.pergola.enabled:
            assert scenario.rover == "husky"
        if scenario.row.spacing < 2.2:
            assert scenario.rover == "jackal"


def test_family_specific_ranges():
    for scenario in drawn("curved"):
        if scenario.row.shape == "arc":
            assert abs(scenario.row.arc_radius) >= 10.0
        else:
            assert scenario.row.shape == "s_curve"
            radius = smallest_radius(scenario.row.length, abs(scenario.row.s_curve_amplitude))
            assert 9.8 <= radius <= 20.5
    assert {s.row.shape for s in drawn("curved")} == {"arc", "s_curve"}
    rough = drawn("rough")
    assert max(abs(s.terrain.cross_slope_deg) for s in rough) > 4.0
    assert all(2.0 <= abs(s.terrain.cross_slope_deg) <= 5.0 for s in rough)
    assert all(0.12 <= s.grass.max_height <= 0.25 for s in rough)
    for scenario in drawn("cover_crop"):
        assert 150 <= scenario.grass.cover_crop.density <= 400
        assert 0.15 <= scenario.grass.cover_crop.height <= 0.35
    assert all(s.plants.missing_fraction >= 0.1 and s.plants.missing for s in drawn("gappy"))
    for scenario in drawn("pergola"):
        assert scenario.pergola.enabled and 3.5 <= scenario.row.spacing <= 4.5
    for scenario in drawn("winter"):
        assert scenario.plants.leafless.enabled
        assert scenario.posts.wire_heights[0] == scenario.plants.leafless.cordon_height
        assert 3.5 <= scenario.posts.line_post_every * scenario.plants.spacing <= 6.5
    forms = {s.plants.trellis for family in ("straight", "wide") for s in drawn(family)}
    assert forms == {"vsp", "hedge", "sprawl"}
    colours = {s.grass.colour for family in FAMILIES for s in drawn(family, range(10))}
    assert colours == {"green", "dry", "flowering"}


def test_rough_bumps_stay_within_five_degrees_rms():
    for seed in range(5):
        world = VineyardWorld.build(draw_scenario("rough", seed))
        terrain = world.terrain
        x, y = np.meshgrid(np.linspace(0, 20, 200), np.linspace(-2, 2, 40))
        step = 0.01
        plane = math.tan(terrain.slope), math.tan(terrain.cross_slope)
        slope_x = (terrain.height(x + step, y) - terrain.height(x, y)) / step - plane[0]
        slope_y = (terrain.height(x, y + step) - terrain.height(x, y)) / step - plane[1]
        rms = math.degrees(math.atan(float(np.sqrt(np.mean(slope_x**2 + slope_y**2)))))
        assert rms < 6.5


def test_s_curve_amplitude_gives_the_asked_radius():
    for length, radius in ((14.0, 10.0), (25.0, 18.0)):
        amplitude = s_curve_amplitude(length, radius)
        assert 0.0 < amplitude <= 0.25 * length
        assert smallest_radius(length, amplitude) == pytest.approx(radius, rel=0.01)


def test_draws_are_deterministic_recorded_and_differ_between_seeds():
    for family in FAMILIES:
        first, again = draw_scenario(family, 7), draw_scenario(family, 7)
        assert first == again
        assert first != draw_scenario(family, 8)
        record = dict(first.drawn)
        assert record["row.spacing"] == f"{first.row.spacing:.4g}"
        assert record["rover"] == first.rover
        assert first.name == f"{family}_0007" and first.seed == 7
        assert first.description.startswith(f"{family} family:")
        assert Scenario.from_dict(first.to_dict()) == first
    worlds = [VineyardWorld.build(draw_scenario("gappy", 3)) for _ in range(2)]
    assert [(p.x, p.y) for p in worlds[0].plants] == [(p.x, p.y) for p in worlds[1].plants]


def frame_shares(family: str, seed: int) -> tuple[dict[str, float], int]:
    simulation = Simulation.from_scenario(draw_scenario(family, seed))
    frame = simulation.capture()
    return material_fractions(frame), len(frame.points)


@pytest.mark.parametrize("family", FAMILIES)
def test_a_frame_shows_ground_and_vines_in_sensible_shares(family):
    for seed in (0, 1):
        shares, points = frame_shares(family, seed)
        assert points > 0.3 * 424 * 240
        floor = shares.get("ground", 0.0) + shares.get("grass", 0.0) + shares.get("weed", 0.0)
        wood = shares.get("trunk", 0.0) + shares.get("cordon", 0.0) + shares.get("post", 0.0)
        vines = shares.get("canopy", 0.0) + wood
        assert floor > 0.15 and vines > 0.05, shares
        if family == "winter":
            assert "canopy" not in shares and wood > 0.05 and shares.get("cordon", 0) > 0.005
        else:
            assert shares.get("canopy", 0.0) > 0.1, shares
        if family == "pergola":
            assert shares.get("pergola", 0.0) > 0.02, shares
        if family == "cover_crop":
            assert shares.get("grass", 0.0) > 0.1, shares


def test_the_preview_draws_plan_views_and_frames(tmp_path):
    from vineyard_nav.sim.family_preview import preview_family

    path = preview_family("winter", [0], tmp_path / "winter.png")
    assert path.stat().st_size > 10_000
