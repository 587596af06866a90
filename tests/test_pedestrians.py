"""The pedestrian probe of stage 03's diagnostic (socialwm.wm.pedestrians)."""
import math

import numpy as np
import pytest
import torch

from socialwm.wm.pedestrians import MAX_M, SECTORS, fit_probe, frame_history, sector_distances, sector_groups


def test_sector_distances_put_each_pedestrian_in_its_bearing_sector_in_the_robot_frame():
    robot = np.array([[0.0, 0.0, math.pi / 2], [1.0, 1.0, 0.0]])           # facing +y; facing +x
    humans = np.array([[[0.0, 1.0], [-2.0, 0.0], [np.nan, np.nan]],       # ahead 1 m; 2 m to its left
                       [[1.0, 0.4], [1.0, 0.9], [9.0, 1.0]]])             # right 0.6 / 0.1 m; far ahead
    y = sector_distances(robot, humans)
    assert y.shape == (2, SECTORS)
    assert y[0, 0] == pytest.approx(1.0) and y[0, 3] == pytest.approx(2.0)  # sector 3: 90 degrees left
    assert np.count_nonzero(y[0] < MAX_M) == 2
    assert y[1, 9] == pytest.approx(0.1) and np.count_nonzero(y[1] < MAX_M) == 1   # the nearer one; 8 m clips


def test_frame_history_repeats_the_episode_start_and_never_crosses_into_the_previous_episode():
    hist = frame_history(np.array([0, 3, 5]), 3)
    assert hist.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4]]


def test_sector_groups_split_the_circle_by_the_camera_view():
    g = sector_groups(90.0)
    assert g == {"in_view": [0, 1, 11], "beside": [2, 3, 9, 10], "behind": [4, 5, 6, 7, 8]}


def _data(n, seed, informative=True):
    rng = np.random.default_rng(seed)
    d_ahead = rng.uniform(0.3, MAX_M, n)
    z = torch.randn(n, 4, 8, generator=torch.Generator().manual_seed(seed)) * 0.1
    if informative:
        z[:, 0, 0] = torch.as_tensor(d_ahead, dtype=torch.float32)          # the latent 'sees' the one ahead
    y = np.full((n, SECTORS), MAX_M, np.float32)
    y[:, 0] = d_ahead
    ep_start = np.arange(0, n + 1, 10)
    return {"z": z, "a": torch.zeros(n, 3), "hist": torch.as_tensor(frame_history(ep_start, 2)), "y": y}


def test_the_probe_finds_a_pedestrian_the_latent_encodes_and_not_one_it_does_not():
    seen = fit_probe(_data(2000, 0), _data(500, 1), 90.0, epochs=6)
    assert seen["groups"]["in_view"]["auroc_near"] > 0.9
    assert seen["groups"]["behind"]["auroc_near"] is None                  # nobody behind: no AUROC
    assert seen["train_frames"] == 2000 and seen["val_frames"] == 500 and seen["history"] == 2
    blind = fit_probe(_data(2000, 0, informative=False), _data(500, 1, informative=False), 90.0, epochs=6)
    assert blind["groups"]["in_view"]["auroc_near"] < 0.7
