"""The notebooks' helpers that point at code lines and plot progress.csv columns."""

import inspect
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from drlurban.agents.sac import SAC  # noqa: E402
from drlurban.experiments import code_lines  # noqa: E402
from drlurban.experiments.code_lines import marked_lines, show_lines  # noqa: E402
from drlurban.experiments.progress_panels import progress_panels, read_progress  # noqa: E402


def test_marked_lines_give_the_file_line_and_code_of_each_marker():
    table = marked_lines(SAC.losses, "(eq. 13)", "(eq. 15)")
    assert list(table["marker"]) == ["(eq. 13)", "(eq. 15)"]
    lines, first = inspect.getsourcelines(SAC.losses)
    for where, code in zip(table["where"], table["code"]):
        path, number = where.rsplit(":", 1)
        assert path == "drlurban/agents/sac.py"
        assert lines[int(number) - first].strip() == code  # the very line of the file
    assert table["code"][0].startswith("v_hat = ")


def test_a_marker_on_several_lines_gives_each_and_a_module_counts_from_line_1():
    table = marked_lines(code_lines, "def ")
    assert len(table) == 3 and table["where"][0].startswith("drlurban/experiments/code_lines.py:")
    number = int(table["where"][0].rsplit(":", 1)[1])
    assert inspect.getsource(code_lines).splitlines()[number - 1].startswith("def _where")


def test_marked_lines_refuse_a_missing_marker_and_bad_inputs():
    with pytest.raises(ValueError, match=r"no line of SAC.losses .* contains 'eq. 99'"):
        marked_lines(SAC.losses, "eq. 99")
    with pytest.raises(ValueError, match="at least one marker"):
        marked_lines(SAC.losses)
    with pytest.raises(ValueError, match="non-blank text, got 3"):
        marked_lines(SAC.losses, 3)
    with pytest.raises(ValueError, match="no source to read"):
        marked_lines(3, "x")


def test_show_lines_prints_one_full_line_each(capsys):
    show_lines(SAC.update, "polyak_(")
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("drlurban/agents/sac.py:") and "polyak_(self.v_target" in out[0]


def progress(tmp_path):
    table = pd.DataFrame({"step": [100, 200, 300], "loss_q": ["", 2.0, 1.0], "eval_return_mean": [1.0, 2.0, 3.0]})
    table.to_csv(tmp_path / "progress.csv", index=False)
    return tmp_path


def test_progress_panels_draw_a_row_per_run_and_leave_out_empty_cells(tmp_path):
    run = progress(tmp_path)
    other = pd.DataFrame({"step": [5000, 10000], "loss_q": [9.0, 8.0], "eval_return_mean": [5.0, 6.0]})
    fig = progress_panels({"live": run, "shipped": other}, ["loss_q", "eval_return_mean"])
    axes = np.array(fig.axes).reshape(2, 2)
    live_q = axes[0, 0].lines[0]
    assert list(live_q.get_xdata()) == [200, 300] and list(live_q.get_ydata()) == [2.0, 1.0]  # no loss before updates
    assert list(axes[1, 1].lines[0].get_ydata()) == [5.0, 6.0]
    assert axes[0, 0].get_title() == "loss_q" and axes[1, 0].get_ylabel() == "shipped"
    assert axes[1, 0].get_xlabel() == "decisions"
    plt.close(fig)


def test_progress_panels_refuse_a_column_not_logged_and_bad_inputs(tmp_path):
    run = progress(tmp_path)
    with pytest.raises(ValueError, match=r"run 'live' logged no column \['loss_v'\]; its columns: \['step'"):
        progress_panels({"live": run}, ["loss_v"])
    with pytest.raises(ValueError, match="non-empty dict"):
        progress_panels({}, ["loss_q"])
    with pytest.raises(ValueError, match="at least one column"):
        progress_panels({"live": run}, [])
    with pytest.raises(ValueError, match="no progress.csv at"):
        read_progress(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="got int"):
        read_progress(3)
    assert read_progress(run / "progress.csv").shape == (3, 3)


def test_a_decorated_function_shows_its_own_file_and_lines():
    from drlurban.agents.ddqn import DDQN
    from drlurban.experiments.code_lines import marked_lines

    table = marked_lines(DDQN.td_target, "a_star =")  # decorated with torch.no_grad()
    where = table["where"].iat[0]
    assert where.startswith("drlurban/agents/ddqn.py:")
    line = int(where.rsplit(":", 1)[1])
    source = Path(__file__).resolve().parents[1] / "drlurban" / "agents" / "ddqn.py"
    assert "a_star =" in source.read_text().splitlines()[line - 1]
