"""Giving way: a robot that would stand within a pedestrian's personal space walks out of it instead; part of
the `social_wm_plus` row (ours, not the paper's; `RecoveryConfig.personal_space_m`).

Why. The planner stands whenever no candidate is admissible, and our pedestrians stop short of a robot that
stands (`sim.humans.robot_clearance_m`), so a robot waiting for a pedestrian in its way stands 0.6 m from
them until one of the two gives up: most of the Social-WM rows' steps within 1 m of a pedestrian are steps
standing, in standoffs of more than 30 steps, and their personal-space compliance falls below A*'s
(docs/method.md, "Social-WM+").

What. The pedestrians are those the depth camera saw (`socialwm.planner.depth_guard`'s memory, each predicted
on its velocity; one cut by the view's edge may stand farther out than its detection, so it is also assumed
EDGE_SPREAD_RAD beyond). The camera looks 90 degrees ahead, so near them the robot only walks where it looks:

- with one of them within `personal_space_m` + BLIND_MARGIN_M, or within BLIND_AFTER_STEPS steps of the
  robot's last give-way (the pedestrian it turned away from is then behind it, out of the camera's view and
  soon out of its memory), a chosen action whose translation leaves the view (backing, stepping aside) keeps
  its turn only;
- when the action then translates the robot less than STAND_M (waiting, holding, turning in place) with one
  of them within `personal_space_m`, it gives way. It walks only where it looks: it turns in place toward
  the chosen direction until the direction lies within the view (VIEW_MARGIN_RAD inside its edge), then walks
  along it at GIVE_WAY_SPEED x fwd_max_m, turning the rest of the way. Each of N_DIRECTIONS directions around
  it is scored as that manoeuvre would go over the next LOOKAHEAD_STEPS steps: standing through the turn,
  then walking (so a step aside, which needs a short turn, beats turning its back on a pedestrian who comes
  on). Of the manoeuvres that stay clear of the map's walls and never bring it within `keep_m` (the depth
  guard's `guard_distance_m`) of a pedestrian nearer than standing would, the one ending farthest from the
  nearest of them (of those within TIE_M of the farthest, the one needing the least turn), if it ends at
  least MIN_GAIN_M farther than standing would.

Only what the robot has enters: the camera's depth row, its pose and the scene's map.
"""
from __future__ import annotations

import math

import numpy as np

from socialwm.sim.robot import wrap_angle, wrap_angle_f

N_DIRECTIONS = 16
STAND_M = 0.02                 # a chosen action translating the robot less than this stands
GIVE_WAY_SPEED = 0.5           # x fwd_max_m per step
MIN_GAIN_M = 0.05              # the walk must end this much farther from the pedestrians than standing
TIE_M = 0.1                    # walks ending this near the farthest one tie: the least turn wins
WALL_MARGIN_M = 0.05           # the walk keeps the robot's radius + this from the walls
VIEW_MARGIN_RAD = math.radians(10.0)
BLIND_MARGIN_M = 0.5           # with a pedestrian remembered within personal space + this, no step leaves the view
BLIND_AFTER_STEPS = 20         # ... nor for this many steps after the robot last gave way
EDGE_SPREAD_RAD = (math.radians(20.0),)
LOOKAHEAD_STEPS = 4            # the manoeuvres are scored over this many steps (the default planning horizon)


def with_edge_hypotheses(pose, pedestrians: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """pedestrians (J, T, 2) plus, for each one whose detection touched the view's edge (edge (J,) -1 right,
    +1 left, 0 neither), copies rotated about the robot by EDGE_SPREAD_RAD further out on that side."""
    out = [pedestrians]
    here = np.asarray(pose, np.float64)[:2]
    for j in np.flatnonzero(edge):
        rel = pedestrians[j] - here
        for a in EDGE_SPREAD_RAD:
            c, s = math.cos(a * edge[j]), math.sin(a * edge[j])
            out.append((here + rel @ np.array([[c, s], [-s, c]]))[None])
    return np.concatenate(out)


def pedestrian_near(pose, pedestrians: np.ndarray, space_m: float) -> bool:
    """Whether one of pedestrians (J, T, 2) is now (index 0) within space_m of the robot at pose."""
    ped = np.asarray(pedestrians, np.float64)
    return ped.shape[0] > 0 and float(np.hypot(*(ped[:, 0] - np.asarray(pose, np.float64)[:2]).T).min()) < space_m


def in_view(action, hfov_rad: float) -> bool:
    """Whether the action's translation (fwd_m, lat_m) points within the camera's view (VIEW_MARGIN_RAD inside
    its edge), or it does not translate the robot."""
    if math.hypot(float(action[0]), float(action[1])) < STAND_M:
        return True
    return abs(math.atan2(float(action[1]), float(action[0]))) <= 0.5 * hfov_rad - VIEW_MARGIN_RAD


def give_way_direction(pose, pedestrians: np.ndarray, grid, robot_cfg, horizon: int, space_m: float,
                       keep_m: float, hfov_rad: float) -> float | None:
    """The world angle [rad] the robot gives way along, or None (no pedestrian within `space_m`, or no walk that
    gains); the arguments as `give_way_action`'s."""
    ped = np.asarray(pedestrians, np.float64).reshape(-1, horizon + 1, 2)
    here, th = np.asarray(pose, np.float64)[:2], float(pose[2])
    if not pedestrian_near(pose, ped, space_m):
        return None
    ang = th + 2 * math.pi * np.arange(N_DIRECTIONS) / N_DIRECTIONS
    u = np.stack([np.cos(ang), np.sin(ang)], axis=1)                                    # (D, 2)
    step = GIVE_WAY_SPEED * float(robot_cfg.fwd_max_m)
    rel = np.abs(wrap_angle(ang - th))
    turns = np.ceil(np.maximum(rel - (0.5 * hfov_rad - VIEW_MARGIN_RAD), 0.0) / float(robot_cfg.yaw_max_rad) - 1e-9)
    walked = np.maximum(np.arange(1, horizon + 1)[None, :] - turns[:, None], 0.0)      # (D, H) steps walked
    xy = here + step * walked[:, :, None] * u[:, None, :]                               # (D, H, 2)
    clear = grid.clearance_lower_bound(xy.reshape(-1, 2)).reshape(xy.shape[:2]).min(axis=1)
    d = np.hypot(*(xy[:, None] - ped[None, :, 1:]).transpose(3, 0, 1, 2))              # (D, J, H)
    d_stand = np.hypot(*(ped[:, 1:] - here).transpose(2, 0, 1))[None]                   # (1, J, H)
    closer = ((d < keep_m) & (d < d_stand - 1e-6)).reshape(len(xy), -1).any(axis=1)
    ok = (clear >= float(grid.radius_m) + WALL_MARGIN_M) & ~closer
    gain = np.where(ok, d[:, :, -1].min(axis=1) - float(d_stand[0, :, -1].min()), -np.inf)
    if not float(gain.max()) >= MIN_GAIN_M:
        return None
    tied = np.flatnonzero(gain >= gain.max() - TIE_M)
    return float(ang[tied[np.argmin(rel[tied])]])


def give_way_action(pose, pedestrians: np.ndarray, grid, robot_cfg, horizon: int, space_m: float,
                    hfov_rad: float, keep_m: float):
    """The give-way action (fwd_m, lat_m, yaw_rad) for this step, or None (no pedestrian within `space_m`, or
    no walk that gains): a turn toward `give_way_direction` while it lies outside the view, else a step along it.

    pose (3,); pedestrians (J, H + 1, 2): each remembered pedestrian's predicted position now and after each of
    the next H = `horizon` steps; grid: the scene's NavGrid for the robot (its wall clearance); keep_m: no step
    of the walk may bring the robot within it of a pedestrian nearer than standing would."""
    a = give_way_direction(pose, pedestrians, grid, robot_cfg, horizon, space_m, keep_m, hfov_rad)
    if a is None:
        return None
    r = wrap_angle_f(a - float(pose[2]))
    yaw = min(max(r, -float(robot_cfg.yaw_max_rad)), float(robot_cfg.yaw_max_rad))
    if abs(r) > 0.5 * hfov_rad - VIEW_MARGIN_RAD:                                       # look before walking
        return np.array([0.0, 0.0, yaw])
    step = GIVE_WAY_SPEED * float(robot_cfg.fwd_max_m)
    fwd, lat = step * math.cos(r), step * math.sin(r)
    scale = min(1.0, float(robot_cfg.lat_max_m) / max(abs(lat), 1e-9))
    return np.array([fwd * scale, lat * scale, yaw])
