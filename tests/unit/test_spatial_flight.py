"""The flight in space: the dimension read from the vehicle (common/layout.py), the OCP,
the plant, the hold and the scenario's checks on the spatial quadrotor."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agents.controller import AgentController
from agents.estimator import unknown_input_cov
from common import scenario as scn
from common import spatial_model as sm
from common.hold import hold_for
from common.layout import PLANAR, SPATIAL, of_states
from common.model import discretise, hover_input_of, nonlinear_step
from mission.closed_loop import closed_loop_metrics, run_closed_loop

HELIX = Path(scn.DEFAULT_SCENARIO).parent / "helix.toml"


@pytest.fixture(scope="module")
def helix() -> scn.Scenario:
    return scn.load(HELIX, {"noise.kind": "none"})


def test_each_layout_names_its_sizes_and_a_state_tells_its_own() -> None:
    assert (PLANAR.nx, PLANAR.nu, PLANAR.dim) == (6, 2, 2)
    assert (SPATIAL.nx, SPATIAL.nu, SPATIAL.dim) == (12, 4, 3)
    assert of_states(6) is PLANAR and of_states(12) is SPATIAL
    with pytest.raises(ValueError, match="no vehicle has 7 states"):
        of_states(7)
    assert [SPATIAL.state_names[i] for i in SPATIAL.position] == ["x", "y", "z"]
    assert [SPATIAL.state_names[i] for i in SPATIAL.velocity] == ["vx", "vy", "vz"]


def test_the_hover_input_of_any_model_cancels_gravity() -> None:
    p = sm.SpatialParams()
    model = discretise(p.hover_model(), 0.05)
    u = hover_input_of(model)
    np.testing.assert_allclose(u, p.hover_input, rtol=1e-12)
    np.testing.assert_allclose(model.Bd @ u + model.cd, 0.0, atol=1e-15)


def test_the_rotor_box_maps_to_the_inputs_and_saturation_keeps_every_rotor_in_it() -> None:
    p = sm.SpatialParams()
    v_hover = np.linalg.solve(p.input_map, p.hover_input)
    np.testing.assert_allclose(v_hover, p.hover_thrust_n / 4 / p.rotor_thrust_max_n)
    wild = np.array([1.0, 0.01, -0.02, 0.003])  # beyond every rotor's reach
    f = p.rotor_thrusts(p.saturate(wild))
    assert np.all(f >= -1e-15) and np.all(f <= p.rotor_thrust_max_n + 1e-15)
    inside = p.hover_input + np.array([0.01, 1e-4, -1e-4, 1e-5])
    np.testing.assert_allclose(p.saturate(inside), inside, rtol=1e-12)


def test_an_unknown_inputs_covariance_is_the_rotor_boxs_uniform_one() -> None:
    p = sm.SpatialParams()
    f_var = p.rotor_thrust_max_n**2 / 12  # a uniform rotor in [0, f_max]
    expected = p.mixer @ (f_var * np.eye(4)) @ p.mixer.T
    np.testing.assert_allclose(unknown_input_cov(p), expected, rtol=1e-12, atol=1e-18)


def test_the_helix_reference_is_one_the_hover_model_flies() -> None:
    """Its tilt gives its acceleration (x'' = g theta, y'' = -g phi) and its body rates the
    tilt's rate, to the central difference's error."""
    ref = scn.load(HELIX).reference.trajectory()
    t, h = np.linspace(0.0, 10.0, 41), 1e-5
    x = ref.state(t)
    accel = (ref.velocity(t + h) - ref.velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(9.81 * x[:, sm.THETA], accel[:, 0], atol=1e-8)
    np.testing.assert_allclose(-9.81 * x[:, sm.PHI], accel[:, 1], atol=1e-8)
    tilt_rate = (ref.state(t + h) - ref.state(t - h))[:, [sm.PHI, sm.THETA]] / (2 * h)
    np.testing.assert_allclose(x[:, [sm.P, sm.Q]], tilt_rate, atol=1e-9)


def test_the_leader_plans_the_helix_from_on_it_to_the_micrometre(helix: scn.Scenario) -> None:
    c = AgentController(helix, "leader")
    x0 = helix.initial_states()["leader"]
    result = c.ocp.solve(
        x0, helix.reference.trajectory().state(np.arange(c.horizon_steps + 1) * helix.time.dt_s)
    )
    assert result.success
    t = np.arange(c.horizon_steps + 1) * helix.time.dt_s
    error = result.states[:, list(SPATIAL.position)] - helix.reference.trajectory().position(t)
    assert np.abs(error).max() < 1e-6


def test_from_two_metres_off_every_planned_rotor_stays_in_its_box(helix: scn.Scenario) -> None:
    c = AgentController(helix, "leader")
    x0 = helix.initial_states()["leader"].copy()
    x0[list(SPATIAL.position)] += [2.0, -1.0, 1.0]
    t = np.arange(c.horizon_steps + 1) * helix.time.dt_s
    result = c.ocp.solve(x0, helix.reference.trajectory().state(t))
    assert result.success
    f = np.linalg.solve(c.params.mixer, result.inputs.T).T
    assert f.min() >= -1e-6 and f.max() <= c.params.rotor_thrust_max_n + 1e-6
    assert f.max() > 0.99 * c.params.rotor_thrust_max_n  # it does push: the bound is what holds it


def test_the_hold_levels_and_stops_a_tilted_vehicle_in_space() -> None:
    p, dt = sm.SpatialParams(), 0.05
    hold = hold_for(p, dt)
    x = np.zeros(sm.NX)
    x[[sm.VX, sm.VY, sm.VZ, sm.PHI, sm.THETA, sm.R]] = [1.0, -0.8, 0.5, 0.3, -0.2, 1.0]
    for _ in range(400):  # 20 s
        u = hold(x)
        assert p.within_rotor_limits(u + 0.0) or np.allclose(p.saturate(u), u)
        x = nonlinear_step(x, u, np.zeros(sm.NX), p, dt)
    assert np.abs(x[[sm.VX, sm.VY, sm.VZ]]).max() < 0.02
    assert np.abs(x[[sm.PHI, sm.THETA, sm.P, sm.Q, sm.R]]).max() < 0.01


def test_four_agents_fly_the_helix_in_their_tetrahedron_with_no_noise(helix: scn.Scenario) -> None:
    short = dataclasses.replace(helix, time=dataclasses.replace(helix.time, duration_s=2.0))
    result = run_closed_loop(short)
    doc = closed_loop_metrics(short, result, run="helix")
    assert doc["tracking_rmse_m"] < 1e-6
    assert max(doc["pair_distance_rmse_m"].values()) < 1e-5
    assert sum(result.failures.values()) == 0


@pytest.mark.parametrize(
    ("overrides", "field", "reason"),
    [
        ({"cost.q_diag": [1.0, 1.0]}, "cost.q_diag", "needs 3 entries for a spatial vehicle"),
        ({"sensors.imu_sigma": [0.01, 0.02]}, "sensors.imu_sigma", "needs 6 entries"),
        ({"reference.kind": "sine"}, "reference.kind", "drawn for a planar vehicle"),
        (
            {"formation.kind": "triangle", "agents.ids": ["leader", "f1", "f2"]},
            "formation.kind",
            r"in \[2\] dimensions",
        ),
        ({"sensors.relative_sigma": [0.05, 0.05]}, "sensors.relative_sigma", "needs 3 entries"),
        ({"safety.rotation_rad": 0.1}, "safety.rotation_rad", "turned in the plane only"),
        ({"safety.obstacles": [{"kind": "disc"}]}, "safety.obstacles[0].kind", "among sphere or cylinder"),
        ({"vehicle.rotor_thrust_max_n": 0.05}, "vehicle.rotor_thrust_max_n", "cannot hold hover"),
    ],
)
def test_a_spatial_scenario_sized_for_the_plane_names_the_field(
    overrides: dict, field: str, reason: str
) -> None:
    with pytest.raises(scn.ScenarioError, match=reason) as err:
        scn.load(HELIX, overrides)
    assert str(err.value).startswith(field)


def test_the_plane_refuses_a_reference_drawn_for_space() -> None:
    with pytest.raises(scn.ScenarioError, match="'helix' is drawn for a spatial vehicle"):
        scn.load(overrides={"reference.kind": "helix"})


def test_the_chi_square_gate_in_space_is_the_3_dof_quantile() -> None:
    from agents.separation import chi_square_quantile

    assert chi_square_quantile(0.9999, 2) == pytest.approx(-2 * np.log(1e-4))
    assert chi_square_quantile(0.9999, 3) == pytest.approx(21.10751, abs=1e-4)  # tables: 21.108
    assert chi_square_quantile(0.95, 3) == pytest.approx(7.814728, abs=1e-5)


def test_a_sphere_and_a_cylinder_are_kept_clear_of_from_their_centre_and_axis() -> None:
    sphere = scn.Obstacle(kind="sphere", x_m=1.0, y_m=2.0, z_m=3.0, radius_m=0.5)
    pillar = scn.Obstacle(kind="cylinder", x_m=1.0, y_m=2.0, radius_m=0.5)
    p = np.array([[1.0, 2.0, 4.0], [4.0, 6.0, 3.0], [1.0, 2.5, -7.0]])
    np.testing.assert_allclose(sphere.clearance_m(p), [0.5, 5.0 - 0.5, np.sqrt(0.25 + 100.0) - 0.5])
    np.testing.assert_allclose(pillar.clearance_m(p), [-0.5, 4.5, 0.0])  # every height the same
    disc = scn.Obstacle(y_m=1.0, z_m=1.0, radius_m=0.2)
    np.testing.assert_allclose(disc.clearance_m(np.array([[1.0, 2.0]])), [0.8])


def test_a_plan_through_a_pillar_meets_a_horizontal_half_space_at_its_surface() -> None:
    from agents.separation import obstacle_half_planes

    safety = scn.SafetySpec(
        obstacles=(scn.Obstacle(kind="cylinder", x_m=0.0, y_m=0.0, radius_m=0.2),),
        obstacle_clearance_m=0.1,
        activation_m=1.0,
    )
    own = np.array([[0.5, 0.0, 1.0], [0.0, 0.4, 2.0]])
    rows = obstacle_half_planes(own, 0.0, safety, 0.0)
    np.testing.assert_allclose(rows.normals[0], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # no z: a wall
    np.testing.assert_allclose(rows.bounds[0], [0.3, 0.3])  # radius and clearance from the axis


def test_a_spatial_scenario_takes_spaces_lists_where_it_leaves_them_out() -> None:
    s = scn.from_dict({"vehicle": {"kind": "spatial"}, "agents": {"ids": ["leader", "f1", "f2", "f3", "f4"]}})
    assert s.layout is SPATIAL and len(s.cost.p_diag) == 12 and len(s.noise.process_gain_diag) == 12
    assert (s.reference.kind, s.formation.kind, s.cost.attitude_about) == ("helix", "cone", "reference")
    assert s.vehicle.ixx_kg_m2 == pytest.approx(1.657171e-5)
    assert scn.load().cost.attitude_about == "zero"  # the plane's cost is as it was


@pytest.mark.parametrize("name", ["helix", "swap3d", "pillars"])
def test_each_spatial_scenario_loads_and_sizes_every_list(name: str) -> None:
    s = scn.load(Path(scn.DEFAULT_SCENARIO).parent / f"{name}.toml")
    assert s.layout is SPATIAL
    assert s.sensor_model().C.shape[1] == 12
    assert {len(s.formation_geometry().offset(a)) for a in s.agents.ids} == {3}


def test_the_scene_draws_a_quadrotor_in_space_turned_by_its_euler_angles() -> None:
    from recorder.scene import _euler_zyx, _matrix

    phi, theta, psi = 0.2, -0.3, 0.7
    x = np.zeros(sm.NX)
    x[[sm.PHI, sm.THETA, sm.PSI]] = phi, theta, psi
    p = sm.SpatialParams()
    thrust_direction = np.array(sm.spatial_rates(x, [p.mass_kg, 0, 0, 0], p)[3:6]) + [0, 0, p.gravity_m_s2]
    np.testing.assert_allclose(_matrix(_euler_zyx(phi, theta, psi)) @ [0, 0, 1], thrust_direction, atol=1e-12)


def test_the_waypoints_reference_stops_at_each_point_and_never_outruns_its_speed() -> None:
    from common.spatial_reference import WaypointsReference

    ref = WaypointsReference(((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.5)), speed_m_s=0.5)
    leg = 1.875 * 1.0 / 0.5  # the first leg's duration (s)
    np.testing.assert_allclose(
        ref.position([0.0, leg, 100.0]), [[0, 0, 1], [1, 0, 1], [1, 1, 1.5]], atol=1e-12
    )
    np.testing.assert_allclose(ref.velocity([0.0, leg, 100.0]), 0.0, atol=1e-12)  # at rest at each
    t, h = np.linspace(0.0, 10.0, 2001), 1e-6
    speed = np.linalg.norm(ref.velocity(t), axis=1)
    assert speed.max() <= 0.5 + 1e-9 and speed.max() > 0.499
    numeric = (ref.position(t + h) - ref.position(t - h)) / (2 * h)
    np.testing.assert_allclose(ref.velocity(t), numeric, atol=1e-7)
    x = ref.state(t)
    accel = (ref.velocity(t + h) - ref.velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(9.81 * x[:, sm.THETA], accel[:, 0], atol=1e-5)


def test_four_agents_fly_through_waypoints_with_no_noise() -> None:
    raw = {
        "vehicle": {"kind": "spatial"},
        "time": {"duration_s": 4.0},
        "noise": {"kind": "none"},
        "agents": {"ids": ["leader", "f1", "f2", "f3"]},
        "reference": {
            "kind": "waypoints",
            "waypoints_m": [[0.0, 0.0, 1.0], [1.0, 0.5, 1.2]],
            "speed_m_s": 0.6,
        },
        "formation": {"kind": "ring", "spacing_m": 0.6},
    }
    s = scn.from_dict(raw)
    result = run_closed_loop(s)
    doc = closed_loop_metrics(s, result, run="waypoints")
    assert doc["tracking_rmse_m"] < 1e-3 and max(doc["pair_distance_rmse_m"].values()) < 1e-2
    np.testing.assert_allclose(
        result.states["leader"][-1, :3], [1.0, 0.5, 1.2], atol=1e-3
    )  # arrived in 3.55 s


def test_the_papers_triangle_stands_in_the_plane_its_normal_names() -> None:
    raw = {
        "vehicle": {"kind": "spatial"},
        "formation": {"kind": "triangle_in_plane", "options": {"normal": [0, 1, 0]}},
    }
    g = scn.from_dict(raw).formation_geometry()
    for f in ("f1", "f2"):
        assert g.offset(f)[1] == pytest.approx(0.0)  # in the XZ-plane
        assert np.linalg.norm(g.offset(f)) == pytest.approx(0.5)
    assert np.linalg.norm(g.offset("f1") - g.offset("f2")) == pytest.approx(0.5)
    raw["formation"]["options"] = {"normal": [1, 0, 0]}
    with pytest.raises(scn.ScenarioError, match=r"formation\.options\.normal: needs"):
        scn.from_dict(raw)
