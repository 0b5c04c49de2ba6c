"""The VAE: shapes, the two loss terms by hand, weights on disk, the frozen encoder; its
training (bf16 and channels-last steps against float32, exact resume, a checkpoint read with
weights_only=True); the metrics on hand-painted pictures whose answers are known."""

import csv
import json
import math

import numpy as np
import pytest
import torch

from drlurban.vae.model import VAE, Encoder, load_weights, loss_terms, object_mask, save_weights
from drlurban.vae import metrics
from drlurban.vae.metrics import layer_iou, layer_masks
from drlurban.vae.training import held_out_report, read_checkpoint, train, train_step

torch.set_num_threads(1)


def test_shapes_follow_the_paper():
    vae = VAE()
    convs = [m for m in vae.encoder.conv if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 64, 128, 256]
    assert all(c.kernel_size == (3, 3) and c.stride == (2, 2) for c in convs)
    x = torch.rand(5, 3, 64, 64)
    logits, mu, log_var = vae(x)
    assert logits.shape == x.shape and mu.shape == (5, 64) and log_var.shape == (5, 64)


def test_kl_and_reconstruction_terms_by_hand():
    # One 1x1 "image" per case is enough for the algebra; the loss sums over pixels.
    images = torch.tensor([[[[1.0]], [[0.0]], [[0.5]]]])  # (1, 3, 1, 1): r=1, g=0, b=0.5
    logits = torch.tensor([[[[0.0]], [[2.0]], [[-1.0]]]])
    mu = torch.tensor([[1.0, 0.0]])
    log_var = torch.tensor([[0.0, math.log(4.0)]])
    terms = loss_terms(logits, images, mu, log_var, object_weight=1.0)
    kl = 0.5 * ((1 + 1 - 0 - 1) + (0 + 4 - math.log(4.0) - 1))

    def bce(z, t):
        p = 1 / (1 + math.exp(-z))
        return -(t * math.log(p) + (1 - t) * math.log(1 - p))

    nll = bce(0.0, 1.0) + bce(2.0, 0.0) + bce(-1.0, 0.5)
    assert terms["kl"].item() == pytest.approx(kl, rel=1e-6)
    assert terms["nll"].item() == pytest.approx(nll, rel=1e-6)
    assert terms["loss"].item() == pytest.approx(kl + nll, rel=1e-6)
    # The pixel is strongly red: a vehicle pixel, so object_weight scales its NLL.
    assert object_mask(images).all()
    weighted = loss_terms(logits, images, mu, log_var, object_weight=5.0)
    assert weighted["nll"].item() == pytest.approx(5 * nll, rel=1e-6)


def test_weights_round_trip_and_bad_files(tmp_path):
    vae = VAE()
    path = tmp_path / "vae.pt"
    save_weights(vae, path, {"seed": 3})
    assert (tmp_path / "vae.json").read_text().strip().startswith("{")
    loaded = load_weights(path)
    for (name, a), (_, b) in zip(vae.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), name
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable torch state_dict"):
        load_weights(tmp_path / "junk.pt")
    torch.save({"something": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="does not hold VAE weights"):
        load_weights(tmp_path / "other.pt")
    state = vae.state_dict()
    state["encoder.mu.bias"] = torch.zeros(64)
    state["encoder.conv.0.weight"] = torch.zeros(16, 3, 3, 3)
    torch.save(state, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="does not match"):
        load_weights(tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="no VAE weights"):
        load_weights(tmp_path / "missing.pt")


def test_encoder_is_the_frozen_mean_of_q():
    vae = VAE().eval()
    encoder = Encoder(vae)
    encoder.train()  # stays in eval mode
    assert not encoder.training
    assert all(not p.requires_grad for p in encoder.parameters())
    images = np.random.default_rng(0).integers(0, 256, size=(2, 64, 64, 3), dtype=np.uint8)
    latents = encoder.encode(images)
    x = torch.as_tensor(images).permute(0, 3, 1, 2).float() / 255
    mu, _ = vae.encoder(x)
    assert latents.shape == (2, 64) and latents.dtype == np.float32
    np.testing.assert_allclose(latents, mu.detach().numpy(), rtol=1e-6, atol=1e-6)


def test_layer_masks_and_iou_on_painted_images():
    image = np.zeros((1, 8, 8, 3), dtype=np.uint8)
    image[0, :, :4] = (128, 128, 128)  # road on the left half
    image[0, 2, :] = (0, 0, 255)  # a route row
    image[0, 5, 5] = (0, 255, 0)  # a newest vehicle pixel
    image[0, 5, 6] = (0, 128, 0)  # an older one: not the newest frame
    image[0, 7, 7] = (255, 0, 0)  # the ego
    masks = layer_masks(image)
    assert masks["road"].sum() == 4 * 7 and masks["route"].sum() == 8
    assert masks["others"].sum() == 1 and masks["ego"].sum() == 1
    assert layer_iou(image, image) == {"road": 1.0, "route": 1.0, "others": 1.0, "ego": 1.0}
    shifted = image.copy()
    shifted[0, 5, 5] = (128, 128, 128)
    shifted[0, 5, 4] = (0, 255, 0)
    assert layer_iou(image, shifted)["others"] == 0.0


def test_latent_observation_is_the_frozen_encoding_of_the_bird_view(tmp_path):
    import gymnasium as gym

    import drlurban  # noqa: F401

    vae = VAE()
    save_weights(vae, tmp_path / "vae.pt")
    env = gym.make("drlurban/Roundabout-v0", scenario="dense", observation="latent",
                   config={"observation_config": {"vae": str(tmp_path / "vae.pt")}})
    assert env.observation_space.shape == (64,) and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    latent = env.unwrapped.observation
    assert obs.shape == (64,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs, Encoder(load_weights(tmp_path / "vae.pt")).encode(latent.image)[0], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="unknown latent observation_config key 'vea'"):
        gym.make("drlurban/Roundabout-v0", observation="latent", config={"observation_config": {"vea": "x"}})


def test_shipped_weights_load():
    from drlurban.vae.model import DEFAULT_WEIGHTS

    vae = load_weights(DEFAULT_WEIGHTS)
    assert vae.latent_size == 64


# --- training -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from drlurban.vae.dataset import collect

    out = tmp_path_factory.mktemp("birdviews")
    collect(out, n=48, seed=0, progress=False)
    return out


def _log_rows(run_dir):
    with (run_dir / "log.csv").open() as f:
        return [row[:-1] for row in csv.reader(f)]  # all but the wall-clock seconds


def test_bf16_and_channels_last_steps_agree_with_float32():
    images = torch.as_tensor(np.random.default_rng(0).integers(0, 256, size=(8, 64, 64, 3), dtype=np.uint8))
    losses = {}
    for name, bf16, memory_format in (("fp32", False, torch.contiguous_format),
                                      ("channels_last", False, torch.channels_last),
                                      ("bf16", True, torch.channels_last)):
        torch.manual_seed(0)
        vae = VAE().to(memory_format=memory_format)
        optimizer = torch.optim.Adam(vae.parameters(), lr=1e-4)
        torch.manual_seed(1)  # the same reparameterisation noise
        terms = train_step(vae, optimizer, images, bf16=bf16, memory_format=memory_format)
        assert terms["loss"].dtype == torch.float32  # the loss is computed in float32
        assert all(p.dtype == torch.float32 for p in vae.parameters())  # so are the weights
        losses[name] = terms["loss"].item()
    assert losses["channels_last"] == pytest.approx(losses["fp32"], rel=1e-5)
    assert losses["bf16"] == pytest.approx(losses["fp32"], rel=1e-2)
    assert losses["bf16"] != losses["fp32"]  # bf16 did run: its rounding shows


def test_resume_continues_exactly_and_keeps_its_settings(tiny_dataset, tmp_path):
    settings = dict(max_images=40, batch_size=16, lr=1e-3, seed=3, progress=False, threads=1)
    straight = train(tiny_dataset, tmp_path / "straight", epochs=2, **settings)
    train(tiny_dataset, tmp_path / "parts", epochs=1, **settings)
    resumed = train(tiny_dataset, tmp_path / "parts", epochs=2, resume=True, **settings)
    assert _log_rows(tmp_path / "parts") == _log_rows(tmp_path / "straight")
    a = load_weights(tmp_path / "straight" / "vae.pt").state_dict()
    b = load_weights(tmp_path / "parts" / "vae.pt").state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert resumed["held_out_iou"] == straight["held_out_iou"]
    state = read_checkpoint(tmp_path / "parts" / "checkpoint.pt")
    assert state["epoch"] == 2 and state["settings"]["lr"] == 1e-3
    with pytest.raises(ValueError, match="other settings.*'lr': \\(0.001, 0.01\\)"):
        train(tiny_dataset, tmp_path / "parts", epochs=3, resume=True, **{**settings, "lr": 1e-2})
    with pytest.raises(FileExistsError, match="already holds a run"):
        train(tiny_dataset, tmp_path / "parts", epochs=3, **settings)


class _WritesAFile:
    """Unpickling this object runs exec(), which writes `path`."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return exec, (f"open({self.path!r}, 'w').write('unpickled')",)


def test_resume_refuses_a_checkpoint_that_carries_a_pickled_object(tiny_dataset, tmp_path):
    settings = dict(max_images=40, batch_size=16, seed=0, progress=False, threads=1)
    run = tmp_path / "run"
    train(tiny_dataset, run, epochs=1, **settings)
    marker = tmp_path / "written-by-the-checkpoint"
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state["epoch"] = _WritesAFile(marker)
    torch.save(state, run / "checkpoint.pt")
    with pytest.raises(ValueError, match="refused"):
        train(tiny_dataset, run, epochs=2, resume=True, **settings)
    assert not marker.exists()
    with pytest.raises(ValueError, match="refused"):
        read_checkpoint(run / "checkpoint.pt")
    assert not marker.exists()
    torch.load(run / "checkpoint.pt", weights_only=False)  # what a plain load would have done
    assert marker.read_text() == "unpickled"


def test_bad_thread_count_is_refused(tiny_dataset, tmp_path):
    with pytest.raises(ValueError, match="threads must be a positive number"):
        train(tiny_dataset, tmp_path / "run", epochs=1, threads=0, progress=False)


# --- metrics on painted pictures -----------------------------------------------------------

GREEN = [(0, round(v), 0) for v in metrics.FRAME_LEVELS]  # newest first: 255, 191, 128, 64
RED = [(round(v), 0, 0) for v in metrics.FRAME_LEVELS]


def _at(distance_ahead_m: float, lateral_m: float = 0.0) -> tuple[int, int]:
    """(row, column) of the pixel `distance_ahead_m` ahead of the ego and `lateral_m` right."""
    x, y = metrics.EGO_PIXEL
    k = metrics.PIXELS_PER_METRE
    return int(round(y - distance_ahead_m * k)), int(round(x + lateral_m * k))


def _scene() -> np.ndarray:
    """Road everywhere, the route straight ahead (3 px wide), the ego, and 2 x 4 px vehicles:
    on the route 10 m ahead, in the next lane (4 m right) 10 m ahead, on the route 18 m ahead,
    on the route behind the ego, and far off the route at ~35 m."""
    image = np.full((64, 64, 3), 128, dtype=np.uint8)
    ego_row, ego_col = _at(0.0)
    image[:, ego_col - 1 : ego_col + 2] = (0, 0, 255)
    image[ego_row - 2 : ego_row + 2, ego_col - 1 : ego_col + 1] = RED[0]
    for ahead, lateral in ((10, 0), (10, 4), (18, 0), (-6, 0), (20, -18)):
        row, col = _at(ahead, lateral)
        image[row - 2 : row + 2, col - 1 : col + 1] = GREEN[0]
    return image


def test_vehicles_distance_and_route_ahead_on_a_painted_scene():
    found = metrics.vehicles(_scene())
    assert len(found) == 5
    assert [v["pixels"].sum() for v in found] == [8] * 5
    by_distance = sorted(found, key=lambda v: v["distance"])
    # Centroids sit half a pixel from the painted spot (a 2 x 4 box centred between pixels).
    distances = [v["distance"] for v in by_distance]
    assert distances[0] == pytest.approx(6, abs=0.7)  # behind, on the route
    assert distances[1] == pytest.approx(10, abs=0.7)  # ahead, on the route
    assert distances[2] == pytest.approx(math.hypot(10, 4), abs=0.7)  # the next lane
    assert distances[3] == pytest.approx(18, abs=0.7)
    assert distances[4] == pytest.approx(math.hypot(20, 18), abs=0.7)
    assert [v["on_route_ahead"] for v in by_distance] == [False, True, False, True, False]


def test_vehicle_recall_counts_half_kept_vehicles_by_band_and_on_the_route_ahead():
    original = _scene()
    reconstruction = original.copy()
    row, col = _at(10, 0)
    reconstruction[row - 2 : row, col - 1 : col + 1] = (0, 0, 255)  # half of it left: still kept
    row, col = _at(18, 0)
    reconstruction[row - 2 : row + 1, col - 1 : col + 1] = (0, 0, 255)  # a quarter left: lost
    row, col = _at(20, -18)
    reconstruction[row - 2 : row + 2, col - 1 : col + 1] = (0, 180, 0)  # too faint: lost
    recall = metrics.vehicle_recall(original[None], reconstruction[None])
    assert recall["all"] == {"vehicles": 5, "kept": 3, "recall": 0.6}
    assert recall["0-10 m"] == {"vehicles": 1, "kept": 1, "recall": 1.0}  # behind, 6 m
    assert recall["10-20 m"] == {"vehicles": 3, "kept": 2, "recall": 2 / 3}
    assert recall["20-30 m"]["vehicles"] == 1 and recall["20-30 m"]["kept"] == 0
    assert recall[">= 30 m"]["vehicles"] == 0 and math.isnan(recall[">= 30 m"]["recall"])
    assert recall["route_ahead"] == {"vehicles": 2, "kept": 1, "recall": 0.5}
    same = metrics.vehicle_recall(original[None], original[None])
    assert same["all"]["recall"] == 1.0 and same["route_ahead"]["vehicles"] == 2


def test_history_frames_are_told_apart_and_scored():
    image = np.zeros((1, 64, 64, 3), dtype=np.uint8)
    for k in range(4):  # one box per frame, older ones further down
        image[0, 10 * k : 10 * k + 4, 5:9] = GREEN[k]
        image[0, 10 * k : 10 * k + 4, 40:42] = RED[k]
    for layer in ("others", "ego"):
        masks = metrics.frame_masks(image, layer)
        assert [int(m.sum()) for m in masks] == ([16] * 4 if layer == "others" else [8] * 4)
        assert all(m[0, 10 * k, 6 if layer == "others" else 40] for k, m in enumerate(masks))
    faded = image.copy()
    faded[0, 30:34, 5:9] = 0  # the oldest green frame lost
    faded[0, 10:14, 40:42] = RED[2]  # the second red frame darkened into the third's level
    history = metrics.history_iou(image, faded)
    assert history["others"] == [1.0, 1.0, 1.0, 0.0]
    assert history["ego"] == [1.0, 0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="unknown vehicle layer"):
        metrics.frame_masks(image, "route")


def test_report_checks_each_goal():
    original = _scene()[None]
    result = metrics.report(original, original)
    assert result["iou"] == {"road": 1.0, "route": 1.0, "others": 1.0, "ego": 1.0}
    assert all(result["goals_met"].values()) and len(result["goals_met"]) == 5
    lost = original.copy()
    lost[lost[..., 1] == 255] = 128  # every other vehicle gone
    result = metrics.report(original, lost)
    assert result["goals_met"]["route_ahead_recall"] is False and result["goals_met"]["iou others"] is False
    assert result["iou"]["others"] == 0.0
    assert result["goals_met"]["iou road"] is True  # 40 more road pixels among ~3 700
    assert result["goals_met"]["iou ego"] is True


def test_report_table_sets_reports_side_by_side_with_the_goals():
    original = _scene()[None]
    lost = original.copy()
    lost[lost[..., 1] == 255] = 128  # every other vehicle gone
    table = metrics.report_table({"kept": metrics.report(original, original), "lost": metrics.report(original, lost)})
    assert list(table.columns) == ["kept", "lost", "goal"]
    assert table.loc["IoU others"].tolist() == ["1.000", "0.000", "0.75"]
    kept, lost_recall = table.loc["recall route_ahead", ["kept", "lost"]]
    assert kept.startswith("1.0000 (") and lost_recall.startswith("0.0000 (0/")
    assert table.loc["recall route_ahead", "goal"] == "0.95" and table.loc["recall all", "goal"] == ""
    assert "held-out loss (KL + NLL)" not in table.index  # metrics.report has no loss; held_out_report does
    with pytest.raises(ValueError, match="at least one report"):
        metrics.report_table({})


def test_held_out_report_matches_the_metrics_on_the_whole_set():
    torch.manual_seed(0)
    vae = VAE().eval()
    images = np.stack([_scene(), np.roll(_scene(), 7, axis=1), _scene()[::-1].copy()])
    report = held_out_report(vae, images, batch_size=2)  # two batches
    whole = metrics.report(images, vae.reconstruct(images))
    keys = ("iou", "history_iou", "vehicle_recall", "goals_met")
    assert json.dumps([report[k] for k in keys]) == json.dumps([whole[k] for k in keys])  # NaN where a set is empty
    assert report["images"] == 3 and set(report["loss"]) == {"loss", "kl", "nll"}
    logits, mu, log_var = vae(torch.as_tensor(images).permute(0, 3, 1, 2).float() / 255, sample=False)
    assert report["loss"]["loss"] == pytest.approx(loss_terms(logits, torch.as_tensor(images).permute(0, 3, 1, 2).float() / 255,
                                                              mu, log_var)["loss"].item(), rel=1e-5)


def test_describe_weights_reads_the_training_budget_beside_the_file(tmp_path):
    from drlurban.vae.model import describe_weights

    assert describe_weights("data/vae-paper/vae.pt") == (
        "data/vae-paper/vae.pt: 100 epochs at lr 0.0001, 47,500 of 50,000 bird-views (2,500 held out)")
    bare = tmp_path / "vae.pt"
    bare.write_bytes(b"")
    assert describe_weights(bare) == f"{bare}: no metadata beside it (vae.json), so no recorded training budget"


def _vae_table():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("vae_table", Path(__file__).resolve().parent.parent / "scripts" / "vae_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_vae_readme_table_is_what_its_script_writes():
    """data/vae/README.md's table of the shipped VAEs (measures, goals, training time) is
    `scripts/vae_table.py`'s output from their files."""
    vae_table = _vae_table()
    text = vae_table.README.read_text()
    assert vae_table.START + "\n" + vae_table.markdown() + "\n" + vae_table.END in text
    assert "| training wall-clock (the sum of the epochs' times in log.csv) | 18 min | 3.1 h |" in text
    for name in ("vae", "vae-velocity"):  # and the IoU on the images held out of each CPU-budget training set
        readme = (vae_table.ROOT / "data" / name / "README.md").read_text()
        assert vae_table.SPLIT_START + "\n" + vae_table.split_table(name) + "\n" + vae_table.SPLIT_END in readme
    assert "| road | 0.895 | 0.893 | 0.9 |" in vae_table.split_table("vae")
    assert "Short of its goal: road (0.895 against 0.9)." in vae_table.split_table("vae")


def test_epoch_times_are_read_across_resumes(tmp_path):
    vae_table = _vae_table()
    log = tmp_path / "log.csv"
    log.write_text("epoch,seconds\n1,100.0\n2,190.0\n3,280.0\n4,95.0\n5,180.0\n")  # resumed before epoch 4
    assert vae_table.epoch_seconds(log).tolist() == [100.0, 90.0, 90.0, 95.0, 85.0]
    assert vae_table.training_time(log) == ("8 min", "median 90 s; the first 100 s; the slowest of the rest 95 s")
