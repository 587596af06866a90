"""The egocentric camera sees what the 2D world holds: correct occlusion, depth along the
optical axis, visible motion, and a top-down view that puts people where they are."""
import math

import numpy as np
import pytest

from socialwm.sim.config import CameraConfig
from socialwm.sim.demo import demo_scene
from socialwm.sim.render import EgoRenderer, render_topdown

RED = (230, 20, 20)
GREEN = (20, 230, 20)


@pytest.fixture(scope="module")
def ren():
    return EgoRenderer(CameraConfig(width=64, height=48))


def wall_at(x_m, half_width_m=50.0):
    """One wall facing a camera at the origin looking along +x."""
    return np.array([[[x_m, -half_width_m], [x_m, half_width_m]]])


def draw(ren, walls, humans=(), colours=(), pose=(0.0, 0.0, 0.0), texture=1, style="home"):
    walls = np.asarray(walls, np.float64).reshape(-1, 2, 2)
    S = len(walls)
    humans = np.asarray(humans, np.float64).reshape(-1, 2)
    colours = np.asarray(colours, np.uint8).reshape(-1, 3)
    return ren.render(walls, np.full(S, texture), np.full((S, 3), 180, np.uint8),
                      np.asarray(pose, np.float64), humans, colours, style=style)


def shirt_row(ren, depth_m):
    """Image row of a point 1.2 m high (shirt) at depth_m."""
    return int(ren.height / 2 - ren.focal_px * (1.2 - ren.camera_height_m) / depth_m)


def is_colour(px, rgb):
    """Pixel is a shaded version of rgb: dominant channel matches."""
    px = px.astype(int)
    return int(np.argmax(px)) == int(np.argmax(rgb)) and px.max() > 2 * np.sort(px)[1]


def test_output_types(ren):
    rgb, depth = draw(ren, wall_at(4.0), [(2.0, 0.5)], [RED])
    assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8 and rgb.flags["C_CONTIGUOUS"]
    assert depth.shape == (48, 64) and depth.dtype == np.float32
    assert np.all(depth > 0) and np.all(depth <= 20.0)


def test_human_in_front_is_in_centre_columns_with_its_colour(ren):
    rgb, depth = draw(ren, wall_at(6.0), [(2.0, 0.0)], [RED])
    row = shirt_row(ren, 1.7)
    centre = [ren.width // 2 - 1, ren.width // 2]
    for col in centre:
        assert is_colour(rgb[row, col], RED)
        # body surface nearest the camera: 2 m - 0.3 m radius
        assert depth[row, col] == pytest.approx(1.7, abs=0.02)
    assert not is_colour(rgb[row, 0], RED) and not is_colour(rgb[row, -1], RED)
    # the person spans about 2 * 0.3 / 1.7 * f columns
    red_cols = [c for c in range(ren.width) if is_colour(rgb[row, c], RED)]
    expected = 2 * 0.3 / 1.7 * ren.focal_px
    assert abs(len(red_cols) - expected) <= 2
    assert min(red_cols) < ren.width / 2 < max(red_cols)


def test_human_behind_a_wall_is_not_drawn(ren):
    empty_rgb, empty_depth = draw(ren, wall_at(3.0), [], [])
    rgb, depth = draw(ren, wall_at(3.0), [(5.0, 0.0)], [RED])
    assert rgb.tobytes() == empty_rgb.tobytes()
    assert depth.tobytes() == empty_depth.tobytes()


def test_nearer_human_occludes_farther_one(ren):
    rgb, _ = draw(ren, wall_at(8.0), [(4.0, 0.0), (2.0, 0.0)], [GREEN, RED])
    row = shirt_row(ren, 1.7)
    c = ren.width // 2
    assert is_colour(rgb[row, c], RED)
    # the farther (green) one is wider than nothing but hidden behind the nearer one here
    green_cols = [x for x in range(ren.width) if is_colour(rgb[row, x], GREEN)]
    assert all(abs(x + 0.5 - ren.width / 2) > 0.3 / 1.7 * ren.focal_px - 1 for x in green_cols)
    # without the near one, green is in the centre
    rgb2, _ = draw(ren, wall_at(8.0), [(4.0, 0.0)], [GREEN])
    assert is_colour(rgb2[shirt_row(ren, 3.7), c], GREEN)


def test_human_partly_behind_wall_edge(ren):
    # a wall piece covering the left half of the view (y > 0) at 2 m, human at 4 m in the middle
    walls = np.concatenate([wall_at(8.0), [[[2.0, 0.0], [2.0, 5.0]]]])
    rgb, depth = draw(ren, walls, [(4.0, 0.0)], [RED])
    row = shirt_row(ren, 3.7)
    red_cols = [x for x in range(ren.width) if is_colour(rgb[row, x], RED)]
    assert red_cols and min(red_cols) >= ren.width // 2          # left half hidden
    assert np.all(depth[row, : ren.width // 2 - 1] == pytest.approx(2.0, abs=1e-4))


def test_wall_depth_is_distance_along_optical_axis(ren):
    for d in (1.5, 3.0, 7.25):
        _, depth = draw(ren, wall_at(d), [], [])
        mid = ren.height // 2
        assert depth[mid, ren.width // 2] == pytest.approx(d, abs=1e-4)
        # along the optical axis, not along the ray: the same in every column
        assert np.allclose(depth[mid], d, atol=1e-4)


def test_wall_vertical_extent_by_perspective(ren):
    _, depth = draw(ren, wall_at(3.0), [], [])
    col = depth[:, ren.width // 2]
    wall_rows = np.flatnonzero(np.isclose(col, 3.0, atol=1e-4))
    f, h2 = ren.focal_px, ren.height / 2
    top = h2 - f * (2.5 - 1.0) / 3.0
    bot = h2 + f * 1.0 / 3.0
    assert abs(wall_rows.min() - top) <= 1 and abs(wall_rows.max() + 1 - bot) <= 1
    # floor below is nearer than the wall, ceiling above too
    assert np.all(col[wall_rows.max() + 1:] < 3.0) and np.all(col[: wall_rows.min()] < 3.0)


def test_nothing_hit_gives_max_depth_in_horizon_rows(ren):
    _, depth = draw(ren, np.zeros((0, 2, 2)), [], [])
    assert np.all(depth[ren.height // 2 - 1: ren.height // 2 + 1] == 20.0)


def test_rotation_changes_view_and_full_turn_is_identical():
    ren = EgoRenderer(CameraConfig(width=64, height=64))
    walls, tex, rgb_w, humans, hrgb = demo_scene(6)
    pose = np.array([2.0, 4.0, 0.3])
    a, da = ren.render(walls, tex, rgb_w, pose, humans, hrgb)
    b, _ = ren.render(walls, tex, rgb_w, pose + [0, 0, 0.05], humans, hrgb)
    c, dc = ren.render(walls, tex, rgb_w, pose + [0, 0, 2 * math.pi], humans, hrgb)
    assert a.tobytes() != b.tobytes()
    assert np.mean(a != c) < 1e-3 and np.allclose(da, dc, atol=1e-5)


def test_rotation_by_small_yaw_shifts_image_sideways():
    ren = EgoRenderer(CameraConfig(width=128, height=64))
    walls, tex, rgb_w, humans, hrgb = demo_scene(0)
    pose = np.array([2.0, 4.0, 0.0])
    dyaw = math.atan(1.0 / ren.focal_px)           # about one column near the centre
    _, d0 = ren.render(walls, tex, rgb_w, pose, humans[:0], hrgb[:0])
    _, d1 = ren.render(walls, tex, rgb_w, pose + [0, 0, dyaw], humans[:0], hrgb[:0])
    mid = 32
    # turning left moves the scene to the right in the image
    centre = slice(48, 80)
    err_shift = np.abs(d1[mid, 49:81] - d0[mid, centre]).mean()
    err_none = np.abs(d1[mid, centre] - d0[mid, centre]).mean()
    assert err_shift < 0.5 * err_none


def test_translation_changes_floor_texture(ren):
    rgb0, _ = draw(ren, wall_at(10.0), [], [])
    rgb1, _ = draw(ren, wall_at(10.0), [], [], pose=(0.07, 0.0, 0.0))
    rgb2, _ = draw(ren, wall_at(10.0), [], [], pose=(0.0, 0.05, 0.0))
    floor = slice(ren.height - 10, ren.height)
    assert np.mean(rgb0[floor] != rgb1[floor]) > 0.2
    assert np.mean(rgb0[floor] != rgb2[floor]) > 0.2


def test_deterministic_bytes():
    walls, tex, rgb_w, humans, hrgb = demo_scene(6)
    pose = np.array([3.0, 4.1, -0.4])
    out = [EgoRenderer(CameraConfig(width=48, height=40)).render(
        walls, tex, rgb_w, pose, humans, hrgb, style=st) for st in ("home", "home", "transfer")]
    assert out[0][0].tobytes() == out[1][0].tobytes()
    assert out[0][1].tobytes() == out[1][1].tobytes()
    assert out[0][0].tobytes() != out[2][0].tobytes()          # styles differ


def test_each_wall_texture_looks_different(ren):
    images = [draw(ren, wall_at(1.5), [], [], texture=t)[0] for t in range(8)]
    for i in range(8):
        for j in range(i + 1, 8):
            assert np.mean(images[i] != images[j]) > 0.05, (i, j)


def test_topdown_draws_human_at_its_pixel():
    walls = np.array([[[0.0, 0.0], [10.0, 0.0]], [[10.0, 0.0], [10.0, 6.0]]])
    img = render_topdown(walls, np.array([1.0, 1.0, 0.0]), np.array([[7.0, 4.0]]),
                         np.array([9.0, 5.0]), px_per_m=20, bounds=(0.0, 0.0, 10.0, 6.0))
    assert img.shape == (120, 200, 3) and img.dtype == np.uint8
    col, row = 7.0 * 20, (6.0 - 4.0) * 20                      # y axis up
    px = img[int(row), int(col)].astype(int)
    assert px[0] > 150 and px[1] < 100 and px[2] < 100         # human red
    assert np.all(img[int(6.0 - 1.0) * 20, 20] != 255)           # robot drawn
    assert np.all(img[int((6.0 - 4.0) * 20), int(3.0 * 20)] == 255)   # free space stays white


def test_sideways_step_moves_floor_the_opposite_way_in_the_image():
    ren = EgoRenderer(CameraConfig(width=128, height=64))
    no_walls = np.zeros((0, 2, 2))
    row, shift = 60, 4
    z_row = ren.focal_px * 1.0 / (row + 0.5 - 32)
    dy = shift * z_row / ren.focal_px              # metres that move row `row` by 4 columns
    a, _ = draw(ren, no_walls, pose=(0.3, 0.2, 0.0))
    b, _ = draw(ren, no_walls, pose=(0.3, 0.2 + dy, 0.0))
    # stepping left (+y) moves what is seen to the right
    right = np.mean(np.any(b[row, 2 * shift:] != a[row, shift:-shift], axis=-1))
    left = np.mean(np.any(b[row, :-2 * shift] != a[row, shift:-shift], axis=-1))
    assert right < 0.05 and left > 0.3


def test_no_state_leaks_between_frames():
    """A frame does not depend on what was rendered before (buffers, cached palettes)."""
    walls, tex, rgb_w, humans, hrgb = demo_scene(6)
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(0.5, 11.5, 12), rng.uniform(0.5, 7.5, 12),
                             rng.uniform(-np.pi, np.pi, 12)])
    used = EgoRenderer(CameraConfig(width=64, height=48))
    other_walls = walls[:10] + 0.3                      # another scene in between
    for i, pose in enumerate(poses):
        used.render(other_walls, tex[:10], rgb_w[:10], pose, humans[:2] + 0.1, hrgb[::-1][:2])
        a = used.render(walls, tex, rgb_w, pose, humans, hrgb, style="transfer")
        b = EgoRenderer(CameraConfig(width=64, height=48)).render(
            walls, tex, rgb_w, pose, humans, hrgb, style="transfer")
        assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes(), i


def test_depth_matches_a_per_column_reference():
    """Centre-row depth equals a slow, loop-based ray cast (walls and human cylinders)."""
    walls, tex, rgb_w, humans, hrgb = demo_scene(6)
    ren = EgoRenderer(CameraConfig(width=32, height=32))
    for pose in ([2.6, 4.0, 0.0], [10.8, 7.0, -2.5], [5.0, 2.0, 1.3]):
        x, y, yaw = pose
        _, depth = ren.render(walls, tex, rgb_w, np.array(pose), humans, hrgb)
        for col in range(ren.width):
            xc = (col + 0.5 - ren.width / 2) / ren.focal_px
            d = np.array([math.cos(yaw) + xc * math.sin(yaw), math.sin(yaw) - xc * math.cos(yaw)])
            best = 20.0
            for (p0, p1) in walls:
                e = p1 - p0
                den = d[0] * e[1] - d[1] * e[0]
                if abs(den) < 1e-12:
                    continue
                w = p0 - (x, y)
                t = (w[0] * e[1] - w[1] * e[0]) / den
                u = (w[0] * d[1] - w[1] * d[0]) / den
                if t > 0 and 0 <= u <= 1:
                    best = min(best, t)
            for h in humans:
                rel = h - (x, y)
                a, b, cc = d @ d, d @ rel, rel @ rel - 0.3 ** 2
                disc = b * b - a * cc
                if disc > 0 and (b - math.sqrt(disc)) / a > 0:
                    best = min(best, (b - math.sqrt(disc)) / a)
            # row 15 / 16 straddle the horizon: wall and human both cover it
            assert depth[15, col] == pytest.approx(best, rel=1e-4, abs=1e-4), (pose, col)
