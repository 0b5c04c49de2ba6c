"""progress_panels: columns drawn together in one panel, and the dashed reference lines."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from drlurban.experiments.progress_panels import progress_panels  # noqa: E402


def table():
    return pd.DataFrame({"step": [100, 200], "reach_entrance": [0.5, 1.0], "reach_goal": [0.0, 0.25],
                         "q_mean": [10.0, 20.0]})


def test_a_tuple_of_columns_shares_a_panel_and_shares_span_0_to_1():
    fig = progress_panels({"live": table()}, [("reach_entrance", "reach_goal"), "q_mean"])
    shares, q = fig.axes
    assert [line.get_label() for line in shares.lines] == ["reach_entrance", "reach_goal"]
    assert list(shares.lines[1].get_ydata()) == [0.0, 0.25]
    assert shares.get_ylim() == (-0.05, 1.05) and shares.get_title() == "entrance, goal"
    assert q.get_ylim() != (-0.05, 1.05)
    plt.close(fig)


def test_a_reference_is_a_dashed_line_in_each_panel_that_holds_its_column():
    fig = progress_panels({"a": table(), "b": table()}, ["q_mean"], references={"q_mean": (392.0, "bound")})
    for ax in fig.axes:
        dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
        assert len(dashed) == 1 and list(dashed[0].get_ydata()) == [392.0, 392.0]
        assert dashed[0].get_label() == "bound"
    plt.close(fig)
    with pytest.raises(ValueError, match=r"reference column 'loss_q' is in no panel; accepted: \['q_mean'\]"):
        progress_panels({"a": table()}, ["q_mean"], references={"loss_q": (1.0, "x")})
    with pytest.raises(ValueError, match=r"each item of columns must be .* got \(\)"):
        progress_panels({"a": table()}, [()])
