"""The front-view camera on constructed scenes with known poses.

Defaults: 90 degrees of horizontal field of view, rendered at 128 px and resized to 64, the
camera 0.8 m ahead of the ego's centre at 1.3 m, looking level: the horizon is the middle
row (31.5 at 64 px) and the image's middle column (31.5) looks straight ahead.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import drlurban  # noqa: F401  (registers the env)
from drlurban.perception.frontview import FrontView
from scenes import ahead, place

NORTH = -np.pi / 2
EGO = (2.0, 58.0, NORTH)  # on the south approach, facing the roundabout


@pytest.fixture(scope="module")
def env():
    task = gym.make("drlurban/Roundabout-v0", scenario="empty", observation="front").unwrapped
    task.reset(seed=0)
    return task


def vehicle_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels of the (reddish) vehicles: red well above green; sky, road and grass are not."""
    return image[..., 0].astype(int) - image[..., 1] > 60


def test_vehicle_straight_ahead_is_centred(env):
    view = place(env, EGO, [ahead(*EGO, 10.0)])
    mask = vehicle_pixels(view.observe())
    rows, cols = np.nonzero(mask)
    assert abs(cols.mean() - 31.5) < 0.5
    assert rows.min() < 31.5 < rows.max()  # 1.5 m tall, seen from 1.3 m: across the horizon
    assert abs((cols.min() + cols.max()) / 2 - 31.5) <= 0.5


def test_nearer_is_larger(env):
    sizes = []
    for distance in (8.0, 16.0, 32.0):
        view = place(env, EGO, [ahead(*EGO, distance)])
        sizes.append(vehicle_pixels(view.render()).sum())
    assert sizes[0] > 2.5 * sizes[1] > 0 and sizes[1] > 2.5 * sizes[2] > 0


def test_right_is_right_and_behind_is_unseen(env):
    view = place(env, EGO, [ahead(*EGO, 10.0, right=3.0)])
    cols = np.nonzero(vehicle_pixels(view.observe()))[1]
    # 3 m right at 9.2 m from the camera: 32 * 3 / 9.2 = 10 px right of the middle
    assert 38 < cols.mean() < 46
    view = place(env, EGO, [ahead(*EGO, -10.0)])
    assert vehicle_pixels(view.observe()).sum() == 0


def test_vehicle_alongside_is_clipped_not_dropped(env):
    view = place(env, EGO, [ahead(*EGO, 3.0, right=-3.5)])  # its rear behind the camera
    mask = vehicle_pixels(view.observe())
    assert mask.sum() > 0
    assert np.nonzero(mask)[1].mean() < 31.5  # on the left


def test_sky_road_ground(env):
    view = place(env, EGO)
    image = view.observe()
    c = view.config
    assert image[5, 31].tolist() == list(c.sky_colour)
    assert image[60, 31].tolist() == list(c.road_colour)  # the lane below the camera
    assert image[36, 2].tolist() == list(c.ground_colour)  # grass, off to the left


def test_settings(env):
    view = FrontView(env, {"size": 32, "render_size": 64, "pitch": 10.0})
    assert view.space.shape == (32, 32, 3)
    place(env, EGO, view=view)
    image = view.observe()
    # looking 10 degrees down moves the horizon 64/2 * tan(10 deg) = 5.6 px up at 64 px
    sky_rows = np.nonzero((image == view.config.sky_colour).all(axis=2).all(axis=1))[0]
    assert sky_rows.max() < 14
    with pytest.raises(ValueError, match="'fov'.*accepted"):
        FrontView(env, {"fov": 90})
    with pytest.raises(ValueError, match="horizontal_fov"):
        FrontView(env, {"horizontal_fov": 200.0})


def test_through_the_env_gymnasium_check():
    env = gym.make("drlurban/Roundabout-v0", scenario="empty", observation="front")
    assert env.observation_space == gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
    check_env(env.unwrapped, skip_render_check=True)
    dense = gym.make("drlurban/Roundabout-v0", scenario="dense", observation="front")
    obs, _ = dense.reset(seed=2)
    for _ in range(3):
        assert dense.observation_space.contains(obs)
        obs, *_ = dense.step(np.array([0.5, 0.0], dtype=np.float32))
