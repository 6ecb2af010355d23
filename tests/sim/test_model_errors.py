"""A malformed or inconsistent model file gives one line naming the field."""
from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any, Callable

import pytest

from sim.model import DEFAULT_MODEL, ModelError, load_model
from sim.world import World

GOOD: dict[str, Any] = json.loads(DEFAULT_MODEL.read_text())


def _set(path: list[Any], value: Any) -> Callable[[dict[str, Any]], None]:
    def f(d: dict[str, Any]) -> None:
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value
    return f


def _del(path: list[Any]) -> Callable[[dict[str, Any]], None]:
    def f(d: dict[str, Any]) -> None:
        for k in path[:-1]:
            d = d[k]
        del d[path[-1]]
    return f


CASES = [
    (_del(["bodies", 3, "mass_kg"]), "bodies[3].mass_kg"),
    (_set(["bodies", 0, "mass_kg"], -1.0), "bodies[0].mass_kg"),
    (_set(["bodies", 2, "mass_kg"], "heavy"), "bodies[2].mass_kg"),
    (_set(["bodies", 4, "shape", "lengths_m"], [0.1, 0.2]), "bodies[4].shape.lengths_m"),
    (_set(["bodies", 4, "shape", "kind"], "cone"), "bodies[4].shape.kind"),
    (_set(["bodies", 5, "rest_pos_m"], [0, 0, float("nan")]), "bodies[5].rest_pos_m"),
    (_set(["bodies", 6, "name"], "torso"), "bodies[6].name"),
    (_set(["joints", 3, "axis"], [0, 0, 0]), "joints[3].axis"),
    (_set(["joints", 7, "parent"], "tail"), "joints[7].parent"),
    (_set(["joints", 12, "upper_deg"], -30), "joints[12].upper_deg"),
    (_del(["joints", 20, "anchor_m"]), "joints[20].anchor_m"),
    (_set(["joints", 1, "child"], "neck"), "joints[1].child"),
    (_set(["totals", "total_mass_kg"], 4.7), "totals.total_mass_kg"),
    (_set(["totals", "n_bodies"], 22), "totals.n_bodies"),
    (_set(["hinge_params", "stop_erp"], None), "hinge_params.stop_erp"),
    (_set(["feet", "left"], "lankle"), "feet.left"),
    (_set(["format"], "other/2"), "format"),
    (_set(["joint_order"], ["hj2", "hj1"] + GOOD["joint_order"][2:]), "joints"),
]


@pytest.mark.parametrize("mutate, field", CASES, ids=[c[1] for c in CASES])
def test_bad_model_gives_one_line_naming_the_field(tmp_path: Path, mutate: Callable[[dict[str, Any]], None],
                                                   field: str) -> None:
    d = copy.deepcopy(GOOD)
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ModelError) as e:
        load_model(p)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: {field}:"), msg
    with pytest.raises(ModelError):
        World(model=p)


def test_invalid_json_names_line(tmp_path: Path) -> None:
    p = tmp_path / "broken.json"
    p.write_text('{"format": "cpgwalk-nao-model/1",\n "bodies": [}\n')
    with pytest.raises(ModelError, match=r"broken\.json: line 2 column \d+: invalid JSON"):
        load_model(p)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "none.json")
