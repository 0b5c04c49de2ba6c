"""The result figures draw what the files say."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import pandas as pd  # noqa: E402

from matplotlib.container import BarContainer  # noqa: E402

from drlurban.experiments import plots  # noqa: E402
from drlurban.task.vocabulary import CHECKPOINTS  # noqa: E402


def curve(folder, returns, stds):
    folder.mkdir()
    pd.DataFrame({"step": [5000, 10000], "eval_return_mean": returns, "eval_return_std": stds}).to_csv(
        folder / "progress.csv", index=False)
    return folder


def test_learning_curves_average_the_seeds_and_shade_half_their_spread(tmp_path):
    a = curve(tmp_path / "a", [100.0, 300.0], [50.0, 50.0])
    b = curve(tmp_path / "b", [200.0, 500.0], [10.0, 10.0])
    fig, ax = plt.subplots()
    plots.learning_curves({"SAC": [a, b], "TD3": [a]}, ax, marks={"goal": 1500.0})
    sac, td3 = ax.lines[0], ax.lines[1]
    assert np.allclose(sac.get_ydata(), [150.0, 400.0]) and sac.get_label() == "SAC (2 seeds)"
    assert np.allclose(td3.get_ydata(), [100.0, 300.0]) and td3.get_label() == "TD3 (1 seed)"
    band = ax.collections[0].get_paths()[0].vertices[:, 1]  # the seeds' std: 50 and 100
    assert np.isclose(band.min(), 150.0 - 25.0) and np.isclose(band.max(), 400.0 + 50.0)
    band_one = ax.collections[1].get_paths()[0].vertices[:, 1]  # one seed: its episodes' std
    assert np.isclose(band_one.min(), 75.0) and np.isclose(band_one.max(), 325.0)
    assert ax.lines[2].get_linestyle() == "--" and ax.lines[2].get_ydata()[0] == 1500.0
    plt.close(fig)


def test_success_bars_draw_each_agent_with_its_interval_beside_the_paper():
    rows = []
    for agent, share in (("selected", 0.6), ("last", 0.4)):
        rows += [{"label": "SAC", "agent": agent, "checkpoint": c, "share": share, "low": share - 0.1, "high": share + 0.05,
                  "seeds": 3, "decisions": 200_000, "paper": 0.5} for c in CHECKPOINTS]
    fig, axes = plt.subplots(1, 1, squeeze=False)
    plots.success_bars(pd.DataFrame(rows), axes)
    ax = axes[0, 0]
    bars = [c for c in ax.containers if isinstance(c, BarContainer)]
    assert [c.get_label() for c in bars] == ["ours, selected agent (3 seeds)", "ours, last agent (3 seeds)", "paper"]
    assert [bar.get_height() for bar in bars[1]] == [0.4] * len(CHECKPOINTS)
    error = bars[0].errorbar.lines[2][0].get_segments()[0][:, 1]  # the first checkpoint's error bar
    assert np.allclose(error, [0.5, 0.65]) and ax.get_title() == "SAC, 200,000 decisions"
    plt.close(fig)


def test_ablation_bars_name_the_stream_of_each_comparison():
    rows = [{"comparison": "frame_skip", "stream": stream, "variant": v, "paper_setting": v == "sac-base", "seeds": 3,
             **{c: 0.5 for c in CHECKPOINTS}, **{c + "_low": 0.4 for c in CHECKPOINTS}, **{c + "_high": 0.6 for c in CHECKPOINTS}}
            for stream in ("validation", "test") for v in ("sac-base", "sac-k10")]
    fig, axes = plt.subplots(2, 1, squeeze=False)
    plots.ablation_bars(pd.DataFrame(rows), axes, {"frame_skip": "k"})
    assert [ax.get_title() for ax in axes[:, 0]] == ["k (validation episodes)", "k (test episodes)"]
    assert sum(isinstance(c, BarContainer) for c in axes[0, 0].containers) == 2  # one bar series a variant
    plt.close(fig)


def test_a_run_family_is_drawn_and_reported_per_scenario():
    """Notebooks 04 to 07 draw and print an algorithm's shipped runs with one call each."""
    from pathlib import Path

    from drlurban.experiments import results_table

    runs = results_table.load_runs(Path(__file__).resolve().parent.parent / "data" / "results")
    fig = plots.family_curves(runs, "sac", {"dense": {"goal": 1500.0}})
    dense, empty = fig.axes
    assert dense.get_title() == "SAC, dense roundabout" and empty.get_title() == "SAC, empty roundabout"
    seeds = results_table.family_runs(runs, "sac", "dense")
    assert dense.lines[0].get_label() == f"SAC ({len(seeds)} seeds)"
    mean = np.mean([pd.read_csv(r["folder"] / "progress.csv")["eval_return_mean"] for r in seeds], axis=0)
    assert np.allclose(dense.lines[0].get_ydata(), mean)
    assert dense.lines[1].get_ydata()[0] == 1500.0 and len(empty.lines) == 1  # the mark, on dense only
    plt.close(fig)
    report = results_table.family_report(runs, "ddpg")
    assert report.startswith("empty roundabout") and "dense roundabout" not in report and "| DDPG s0 | 50 |" in report
    assert "reproduce --only td3" in results_table.family_report([], "td3") and plots.family_curves([], "td3") is None


def test_progress_curve_shades_half_the_evaluation_spread(tmp_path):
    run = curve(tmp_path / "run", [100.0, 300.0], [40.0, 20.0])
    ax = plots.progress_curve(run)
    assert np.allclose(ax.lines[0].get_ydata(), [100.0, 300.0])
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    assert np.isclose(band.min(), 80.0) and np.isclose(band.max(), 310.0)
    plt.close(ax.figure)


def test_an_episode_animation_shows_every_chosen_frame_titled_by_its_decision():
    from drlurban.experiments.demo import animation

    frames = [np.full((4, 4, 3), i, dtype=np.uint8) for i in range(7)]
    movie = animation(frames, every=3)
    shown = list(movie.new_frame_seq())
    assert shown == [0, 3, 6]
    movie._func(3)  # draw decision 3
    image = movie._fig.axes[0].images[0]
    assert (np.asarray(image.get_array()) == 3).all()
    assert movie._fig.axes[0].get_title() == "decision 3"
    assert movie.to_jshtml().count("data:image/png") == 3  # what a notebook displays: the 3 frames
    with pytest.raises(ValueError, match="every must be a positive number of frames, got 0"):
        animation(frames, every=0)
