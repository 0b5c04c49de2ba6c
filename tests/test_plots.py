"""The result figures draw what the files say."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from drlurban.experiments import plots  # noqa: E402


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
