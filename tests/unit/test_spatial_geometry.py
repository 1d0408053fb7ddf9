"""References, formations and separation in space (common/spatial_reference.py,
common/spatial_formation.py, agents/separation.half_spaces) against analytic results."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents import separation
from common import formation as planar
from common import scenario as scn
from common import spatial_formation as sf
from common import spatial_model as sm
from common.sensors import RelativeSensor, SpatialRelativeSensor
from common.spatial_reference import HelixReference, LemniscateReference


@pytest.mark.parametrize("reference", [HelixReference(), LemniscateReference(half_width_m=1.5)])
def test_each_reference_state_carries_the_derivative_of_its_position(reference) -> None:
    t = np.linspace(0.0, 20.0, 401)
    h = 1e-6
    numeric = (reference.position(t + h) - reference.position(t - h)) / (2 * h)
    states = reference.state(t)
    assert states.shape == (401, sm.NX)
    np.testing.assert_allclose(states[:, list(sm.POSITION)], reference.position(t))
    np.testing.assert_allclose(states[:, [sm.VX, sm.VY, sm.VZ]], numeric, atol=1e-8)
    assert not states[:, [sm.PSI, sm.R]].any()  # no yaw: the tilt flies the curve (test_spatial_flight.py)


def test_the_helix_keeps_its_radius_and_climbs_at_its_rate() -> None:
    helix = HelixReference(radius_m=1.2, omega_rad_s=0.4, climb_m_s=0.15, centre_m=(0.5, -1.0), z_start_m=1.0)
    t = np.linspace(0.0, 30.0, 301)
    p = helix.position(t)
    np.testing.assert_allclose(np.hypot(p[:, 0] - 0.5, p[:, 1] + 1.0), 1.2)
    np.testing.assert_allclose(p[:, 2], 1.0 + 0.15 * t)
    np.testing.assert_allclose(np.linalg.norm(helix.velocity(t), axis=-1), np.hypot(1.2 * 0.4, 0.15))


def test_the_lemniscate_crosses_its_centre_and_spans_its_width() -> None:
    eight = LemniscateReference(half_width_m=2.0, omega_rad_s=0.5, z_m=1.3)
    np.testing.assert_allclose(eight.position(0.0), [0.0, 0.0, 1.3])
    t = np.linspace(0.0, 4 * np.pi, 2001)  # one period: 2 pi / omega
    p = eight.position(t)
    assert p[:, 0].max() == pytest.approx(2.0, abs=1e-6) and p[:, 1].max() == pytest.approx(1.0, abs=1e-5)


def test_the_tetrahedron_has_six_equal_edges_behind_the_leader() -> None:
    f = sf.tetrahedron("leader", ("f1", "f2", "f3"), 0.8)
    assert len(f.edges) == 6
    np.testing.assert_allclose([e.distance_m for e in f.edges], 0.8)
    assert all(f.offset(a)[0] < 0 for a in ("f1", "f2", "f3"))
    np.testing.assert_allclose(sum(f.offset(a) for a in ("f1", "f2", "f3"))[1:], 0.0, atol=1e-15)


def test_the_triangle_in_the_yz_plane_is_the_papers_and_in_any_plane_keeps_its_distances() -> None:
    paper = planar.triangle("leader", ("f1", "f2"), 0.5, 0.5)
    yz = sf.triangle_in_plane(
        "leader", ("f1", "f2"), 0.5, 0.5, normal=[1.0, 0.0, 0.0], travel=[0.0, 1.0, 0.0]
    )
    for a in ("f1", "f2"):
        np.testing.assert_allclose(yz.offset(a), [0.0, *paper.offset(a)], atol=1e-15)
    normal = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    tilted = sf.triangle_in_plane("leader", ("f1", "f2"), 0.6, 0.4, normal=normal)
    assert {e.name: round(e.distance_m, 12) for e in tilted.edges} == {
        "leader-f1": 0.6,
        "leader-f2": 0.6,
        "f1-f2": 0.4,
    }
    for a in ("f1", "f2"):
        assert abs(tilted.offset(a) @ normal) < 1e-12
    with pytest.raises(ValueError, match="travel"):
        sf.triangle_in_plane("leader", ("f1", "f2"), 0.6, 0.4, normal=[1.0, 0.0, 0.0], travel=[1.0, 0.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(
    own=arrays(np.float64, (4, 3), elements=st.floats(-3, 3)),
    other=arrays(np.float64, (4, 3), elements=st.floats(-3, 3)),
    trial=arrays(np.float64, (4, 3), elements=st.floats(-3, 3)),
    radius=st.floats(0.1, 1.0),
)
def test_a_position_a_half_space_admits_keeps_its_distance_in_space(own, other, trial, radius) -> None:
    rows = separation.half_spaces(own, other[None], np.array([radius]), activation_m=10.0)
    met = np.sum(rows.normals[0] * trial, axis=-1) >= rows.bounds[0]
    distance = np.linalg.norm(trial - other, axis=-1)
    assert np.all(distance[met] >= radius - 1e-9)
    np.testing.assert_allclose(np.linalg.norm(rows.normals[0], axis=-1), 1.0)


def test_the_half_spaces_in_the_plane_are_the_planar_half_planes_unturned() -> None:
    rng = np.random.default_rng(1)
    own, others = rng.normal(size=(30, 2)), rng.normal(size=(3, 30, 2))
    radius = np.array([0.4, 0.5, 0.6])
    safety = scn.load(overrides={"safety.rotation_rad": 0.0}).safety
    planar_rows = separation._planes(own, others, radius, safety)
    rows = separation.half_spaces(own, others, radius, safety.activation_m)
    np.testing.assert_allclose(rows.normals, planar_rows.normals, atol=1e-15)
    np.testing.assert_allclose(rows.bounds, planar_rows.bounds, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    own=arrays(np.float64, (3,), elements=st.floats(-5, 5)),
    other=arrays(np.float64, (3,), elements=st.floats(-5, 5)),
)
def test_a_clean_spatial_reading_puts_the_other_where_it_is(own, other) -> None:
    sensor = SpatialRelativeSensor(range_m=20.0, sigma=(0.05, 0.01, 0.01), noisy=False)
    reading = sensor.read(own, other, np.zeros(3))
    assert reading is not None and reading[0] == pytest.approx(np.linalg.norm(other - own))
    np.testing.assert_allclose(sensor.position(own, reading), other, atol=1e-9)


def test_the_spatial_sensor_reads_nothing_out_of_range_and_its_sigma_grows_with_range() -> None:
    sensor = SpatialRelativeSensor(range_m=2.0, sigma=(0.05, 0.01, 0.02), noisy=True)
    assert sensor.read(np.zeros(3), np.array([1.5, 1.5, 0.5]), np.zeros(3)) is None
    assert sensor.position_sigma(1.0) == 0.05 and sensor.position_sigma(10.0) == pytest.approx(0.2)
    # in the YZ-plane, the planar sensor's reading is the spatial one's range and elevation
    flat = RelativeSensor(range_m=2.0, sigma=(0.05, 0.01), noisy=False)
    own, other = np.array([0.0, 0.2, 1.0]), np.array([0.0, 1.0, 1.6])
    planar_reading = flat.read(own[1:], other[1:], np.zeros(2))
    spatial_reading = SpatialRelativeSensor(2.0, (0.05, 0.01, 0.01), False).read(own, other, np.zeros(3))
    assert spatial_reading[0] == pytest.approx(planar_reading[0])
    assert spatial_reading[2] == pytest.approx(planar_reading[1])  # y forward in the plane: azimuth 90 deg


def _rigidity_rank(f: planar.Formation) -> int:
    """The rank of the formation's rigidity matrix (one row per edge, d columns per agent)."""
    names = sorted(f.slots)
    d = len(next(iter(f.slots.values())))
    m = np.zeros((len(f.edges), d * len(names)))
    for row, e in enumerate(f.edges):
        diff = f.offset(e.a) - f.offset(e.b)
        i, j = names.index(e.a), names.index(e.b)
        m[row, d * i : d * i + d], m[row, d * j : d * j + d] = diff, -diff
    return int(np.linalg.matrix_rank(m))


@pytest.mark.parametrize("n_followers", [3, 5, 9, 19])
def test_the_cone_wedge_is_minimally_rigid_in_space_and_keeps_its_arms(n_followers: int) -> None:
    followers = tuple(f"f{i + 1}" for i in range(n_followers))
    f = sf.from_offsets("leader", followers, sf.cone_offsets(n_followers, 0.6))
    n = n_followers + 1
    assert len(f.edges) == 3 * n - 6 and _rigidity_rank(f) == 3 * n - 6  # rigid, no edge to spare
    for i, a in enumerate(followers):
        row = i // 4 + 1
        assert np.linalg.norm(f.offset(a)) == pytest.approx(row * 0.6)
        assert f.offset(a)[0] == pytest.approx(-row * 0.6 * np.cos(np.pi / 6))


def test_the_ring_is_even_and_behind_the_leader() -> None:
    offsets = np.array(sf.ring_offsets(6, radius_m=0.8, depth_m=0.5))
    np.testing.assert_allclose(offsets[:, 0], -0.5)
    np.testing.assert_allclose(np.hypot(offsets[:, 1], offsets[:, 2]), 0.8)
    gaps = np.linalg.norm(offsets - np.roll(offsets, 1, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 0.8)  # a hexagon's side is its radius
    f = sf.from_offsets("leader", tuple(f"f{i}" for i in range(1, 7)), offsets)
    assert _rigidity_rank(f) == 3 * 7 - 6
