"""The swarm as a Foxglove scene (recorder/scene.py): poses, marks, edges and the plot records,
and the shipped Foxglove layout against the channels the live view makes."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from foxglove import messages as fm

from common import scenario as scn
from recorder.live_view import SCENE_TOPIC, plot_topics
from recorder.scene import REFERENCE_EVERY, SceneBuilder, StepView
from recorder.viewer import protobuf_class

ROOT = Path(__file__).resolve().parents[2]


def _view(paper: scn.Scenario, **kw) -> StepView:
    x0 = paper.initial_states()
    truth = {a: x.copy() for a, x in x0.items()}
    truth["f1"][4] = 0.3  # roll, rad
    return StepView(step=7, t_s=0.35, truth=truth, leader=paper.leader, **kw)


def _decoded(scene: fm.SceneUpdate):
    """The Foxglove message objects are write-only: read one back through its wire format."""
    schema = fm.SceneUpdate.get_schema()
    return protobuf_class(schema.name, bytes(schema.data)).FromString(scene.encode())


@pytest.fixture(scope="module")
def paper() -> scn.Scenario:
    return scn.load()


def test_each_body_is_at_its_truth_tilted_by_its_roll(paper: scn.Scenario) -> None:
    view = _view(paper)
    poses = {e.id: e for e in _decoded(SceneBuilder(paper).scene(view)).entities}
    assert {"formation", "too_close", "quad/leader", "quad/f1", "quad/f2"} == set(poses)
    # the reference curve is drawn at step 0 and every REFERENCE_EVERY steps (it stays)
    first = _decoded(SceneBuilder(paper).scene(dataclasses.replace(view, step=REFERENCE_EVERY)))
    assert "reference" in {e.id for e in first.entities}
    f1 = poses["quad/f1"].cubes[0].pose
    assert (f1.position.x, f1.position.y, f1.position.z) == (0.0, view.truth["f1"][0], view.truth["f1"][2])
    assert f1.orientation.x == pytest.approx(math.sin(0.15), abs=1e-15)
    assert f1.orientation.w == pytest.approx(math.cos(0.15), abs=1e-15)
    assert "leader" in poses["quad/leader"].texts[0].text
    assert poses["quad/leader"].timestamp.nanos == 350_000_000


def test_fail_safe_and_departed_agents_are_marked(paper: scn.Scenario) -> None:
    view = _view(paper, failsafe=frozenset({"f1"}), departed=frozenset({"f2"}))
    decoded = _decoded(SceneBuilder(paper).scene(view))
    texts = {e.id: e.texts[0].text for e in decoded.entities if e.texts}
    colours = {e.id: e.cubes[0].color for e in decoded.entities if e.cubes}
    assert "fail-safe" in texts["quad/f1"] and "departed" in texts["quad/f2"]
    assert colours["quad/f1"].r > 0.8 and colours["quad/f1"].g < 0.2  # red
    assert colours["quad/f2"].a < 1.0  # faded


def test_plot_records_are_the_step_s_errors(paper: scn.Scenario) -> None:
    """The initial states sit on the formation's slots: the pair errors are the distances'
    departures from Table I's, computed here by hand."""
    view = _view(paper, controls={"f1": np.array([0.27, 1e-7])}, solve_ms={"leader": 1.5})
    records = SceneBuilder(paper).plots(view)
    geometry = paper.formation_geometry(paper.leader)
    for pair, err in ((k, v) for k, v in records["/plot/pairs"].items() if k != "t_s"):
        a, b = pair.split("-")
        d = np.hypot(*(view.truth[a][[0, 2]] - view.truth[b][[0, 2]]))
        assert err == pytest.approx(abs(d - geometry.neighbours(a)[b]), abs=1e-15)
    assert records["/plot/control/f1"]["torque_n_m"] == 1e-7
    assert records["/plot/control/f1"]["torque_max_n_m"] == paper.vehicle.params().torque_max_n_m
    assert records["/plot/solve/leader"]["solve_ms"] == 1.5
    assert set(records) <= {*plot_topics(paper.agents.ids), SCENE_TOPIC}


def test_the_foxglove_layout_plots_fields_the_live_view_sends(paper: scn.Scenario) -> None:
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    topics = set(plot_topics(paper.agents.ids))
    view = _view(
        paper,
        controls={a: np.zeros(2) for a in paper.agents.ids},
        solve_ms=dict.fromkeys(paper.agents.ids, 1.0),
        estimates={a: np.zeros(6) for a in paper.agents.ids},
    )
    records = SceneBuilder(paper).plots(view)
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    assert paths
    for path in paths:
        topic, _, name = path.partition(".")
        assert topic in topics and name in records[topic], path
    assert layout["configById"]["3D!swarm"]["topics"] == {SCENE_TOPIC: {"visible": True}}


def test_a_pair_closer_than_the_safety_distance_is_drawn_and_labelled() -> None:
    paper = scn.load(overrides={"safety.separation_m": 0.3})
    view = _view(paper)
    entities = {e.id: e for e in _decoded(SceneBuilder(paper).scene(view)).entities}
    assert not entities["too_close"].lines  # the initial triangle keeps 0.5 m
    truth = {a: x.copy() for a, x in view.truth.items()}
    truth["f2"][[0, 2]] = truth["f1"][[0, 2]] + [0.2, 0.0]  # 0.2 m from f1
    close = dataclasses.replace(view, truth=truth)
    too_close = {e.id: e for e in _decoded(SceneBuilder(paper).scene(close)).entities}["too_close"]
    assert len(too_close.lines) == 1 and too_close.texts[0].text == "f1-f2 0.20 m < 0.30 m"
    record = SceneBuilder(paper).plots(close)["/plot/separation"]
    assert record["f1-f2"] == pytest.approx(0.2) and record["min_m"] == pytest.approx(0.2)
    assert record["limit_m"] == 0.3
