"""bench/quality.py's grid of configurations and seeds over worker processes."""

from __future__ import annotations

from bench.quality import fly_grid


def _echo(config: dict, seeds: list[int]) -> list[dict]:
    """A run of seeds as a worker flies it: one result per seed, in order."""
    return [{"config": config["name"], "seed": s, "run": tuple(seeds)} for s in seeds]


def test_each_worker_flies_a_run_of_one_configurations_seeds_and_their_order_is_kept() -> None:
    flown = fly_grid("test", _echo, [{"name": "a"}, {"name": "b"}], [0, 1, 2, 3, 4], jobs=2)
    assert [[r["seed"] for r in rows] for rows in flown] == [[0, 1, 2, 3, 4]] * 2
    assert [{r["config"] for r in rows} for rows in flown] == [{"a"}, {"b"}]
    # two runs a configuration (one a worker), each built once by the worker that flies it
    assert {r["run"] for r in flown[0]} == {(0, 1, 2), (3, 4)}
    lone = fly_grid("test", _echo, [{"name": "a"}], [7], jobs=2)
    assert lone == [[{"config": "a", "seed": 7, "run": (7,)}]]
