"""scripts/evaluate_many.py: many evaluate records in one process give the flights of separate calls."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from hppo_uav.cli import main

ROOT = Path(__file__).resolve().parents[1]
TIMINGS = {"decision_us_per_step", "decision_ms_per_episode"}


def _script():
    spec = importlib.util.spec_from_file_location("evaluate_many", ROOT / "scripts" / "evaluate_many.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_records_in_one_process_equal_separate_calls_and_a_finished_one_is_kept(tmp_path, capsys):
    args = ["--algo", "reactive", "--scenario", "paper-5", "--episodes", "2"]
    assert main(["evaluate", *args, "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)

    kept = tmp_path / "out" / "kept.json"
    kept.parent.mkdir()
    kept.write_text('{"mine": 1}')
    lines = [f"{tmp_path / 'out' / 'a.json'} {' '.join(args)}",
             f"{tmp_path / 'out' / 'b.json'} --algo reactive --scenario paper-5 --episodes 1 --seed 1",
             f"{kept} {' '.join(args)}", ""]
    assert _script().run(lines) == 0
    a, b = (json.loads((tmp_path / "out" / n).read_text()) for n in ("a.json", "b.json"))
    assert {k: v for k, v in a.items() if k not in TIMINGS} == {k: v for k, v in alone.items() if k not in TIMINGS}
    assert a["episodes"] == 2 and b["episodes"] == 1
    # --seed 1 flies the second scenario of the first call (and the two scenarios differ)
    assert {k: v[0] for k, v in b["per_episode"].items()} == {k: v[1] for k, v in alone["per_episode"].items()}
    assert alone["per_episode"]["length_m"][0] != alone["per_episode"]["length_m"][1]
    assert json.loads(kept.read_text()) == {"mine": 1}  # a finished record is not flown again
    assert (tmp_path / "out" / "COMMIT").read_text().strip() != ""
    assert not list((tmp_path / "out").glob("*.part"))


def test_a_failing_evaluation_stops_the_batch_with_its_exit_code(tmp_path, capsys):
    lines = [f"{tmp_path / 'bad.json'} --algo reactive --scenario no-such-preset --episodes 1",
             f"{tmp_path / 'never.json'} --algo reactive --episodes 1"]
    assert _script().run(lines) == 2
    err = capsys.readouterr().err
    assert "no-such-preset" in err and "exit code 2" in err
    assert not (tmp_path / "bad.json").exists() and not (tmp_path / "never.json").exists()
