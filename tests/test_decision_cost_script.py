"""benchmarks/decision_cost.py runs end to end on a tiny case and reports every policy it was asked for."""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "decision_cost.py"


def load():
    spec = importlib.util.spec_from_file_location("decision_cost", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_decision_cost_times_the_learned_planner_with_the_escape(tmp_path):
    out = tmp_path / "cost.json"
    args = ["--sizes", "20", "--rounds", "1", "--steps", "2", "--num-envs", "2", "--escape-after", "40"]
    result = load().main([*args, "--json", str(out)])
    (row,) = result["rows"]
    for name in ("learned", "astar_replan", "fov_replan", "learned_escape"):
        assert row[name]["median"] > 0
    assert row["ratio_escape_learned"] == row["learned_escape"]["median"] / row["learned"]["median"]
    assert result["escape_after"] == 40 and out.exists()
    plain = load().main(["--sizes", "20", "--rounds", "1", "--steps", "2", "--num-envs", "2"])
    assert "learned_escape" not in plain["rows"][0] and plain["escape_after"] is None
    cycle = load().main([*args, "--escape-cycle", "20"])
    assert cycle["rows"][0]["learned_escape"]["median"] > 0 and cycle["escape_cycle"] == 20
    assert plain["symmetry"] is None
    views = load().main([*args, "--escape-cycle", "20", "--symmetry", "dihedral"])
    assert views["symmetry"] == "dihedral" and views["rows"][0]["learned_escape"]["median"] > 0


def test_decision_cost_refuses_an_escape_below_one():
    with pytest.raises(SystemExit):
        load().main(["--escape-after", "0"])


@pytest.mark.parametrize(
    "args",
    [["--escape-cycle", "20"], ["--escape-after", "40", "--escape-cycle", "1"], ["--symmetry", "rot45"]],
    ids=["cycle-alone", "cycle-1", "unknown-views"],
)
def test_decision_cost_refuses_bad_escapes_and_views(args):
    with pytest.raises(SystemExit):
        load().main(args)
