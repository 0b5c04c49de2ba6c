"""scripts/compare_learning_curves.py: block means of the evaluations during training."""

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_learning_curves.py"


def _script():
    spec = importlib.util.spec_from_file_location("compare_learning_curves", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(tmp_path, name, steps, entrance, q=None):
    run = tmp_path / name
    run.mkdir()
    rows = {"step": steps, "eval_return_mean": [10.0 * s / 1000 for s in steps], "reach_entrance": entrance}
    for c in ("first_exit", "second_exit", "desired_exit", "goal"):
        rows[f"reach_{c}"] = [0.0] * len(steps)
    if q is not None:
        rows["q_mean"] = q
    pd.DataFrame(rows).to_csv(run / "progress.csv", index=False)
    return run


def test_block_means_group_evaluations_by_their_decisions(tmp_path, capsys):
    script = _script()
    run = _run(tmp_path, "a", [5000, 10000, 15000, 20000, 25000], [0.2, 0.4, 0.6, 0.8, 1.0], q=[1, 2, 3, 4, 5])
    means = script.block_means(run, block=10000, until=20000)
    assert list(means.index) == [10000, 20000]  # (0, 10k] and (10k, 20k]; 25k dropped by until
    assert list(means["evaluations"]) == [2, 2]
    assert means["reach_entrance"].tolist() == pytest.approx([0.3, 0.7])
    assert means["q_mean"].tolist() == pytest.approx([1.5, 3.5])
    other = _run(tmp_path, "b", [5000, 10000], [1.0, 1.0])  # no q_mean column (SAC)
    script.main([str(run), str(other), "--block", "10000"])
    out = capsys.readouterr().out
    assert "entrance 0.60" in out  # all five evaluations of run a
    assert "q_mean" not in out.split(str(other))[1]
    with pytest.raises(SystemExit, match="no progress.csv"):
        script.main([str(tmp_path)])
    with pytest.raises(SystemExit, match="--block must be a positive"):
        script.main([str(run), "--block", "0"])
