"""How the human collisions of a closed-loop run happen (ours; the paper has no such table).

H-Coll counts episodes with contact; it does not say who walked into whom. For every collision
episode this reads the npz log (docs/artifacts.md) and takes the pedestrian nearest the robot at the
last step (the contact that ended the episode), then measures, over the `window` steps before it:

- `moving`: the robot's commanded translation at the contact step is at least `moving_m` per step
  (else it stood or turned in place);
- `in_view`: the pedestrian was inside the forward camera's field of view `window` steps before
  contact (|bearing| <= hfov / 2), i.e. the policy could have seen it coming;
- `robot_share`: the share of the gap closed by the robot's own motion (each step's displacement of
  robot and pedestrian projected on the line between them; NaN when neither closed it).

A low robot share with `moving` false is a pedestrian walking into a robot that stood still: the
keep-out residual of the safety check (paper eq. 7) cannot flag it, since a chunk without
translation has nothing to cut.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from socialwm.report.eval import COLOURS, LABELS, load_log
from socialwm.report.figures import md_table, plt, save_figure
from socialwm.sim.robot import body_frame_f

WINDOW = 4        # steps before contact (1 s at the default 0.25 s per step)
MOVING_M = 0.05   # commanded translation per step [m] from which the robot counts as moving


@dataclass(frozen=True)
class Collision:
    episode: str
    step: int                 # index of the contact step (the episode's last)
    rel_xy: tuple[float, float]  # the pedestrian in the robot's body frame at contact [m] (x ahead, y left)
    bearing_deg: float        # its bearing then (0 = straight ahead, + = left), in (-180, 180]
    moving: bool
    in_view: bool
    robot_share: float


def _body_xy(robot_pose: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """point in the robot's body frame (x ahead, y left) [m]."""
    fwd, lat, _ = body_frame_f(*map(float, robot_pose[:3]), float(point[0]), float(point[1]), float(robot_pose[2]))
    return fwd, lat


def _bearing(robot_pose: np.ndarray, point: np.ndarray) -> float:
    fwd, lat = _body_xy(robot_pose, point)
    return float(np.degrees(np.arctan2(lat, fwd)))


def collision_of(log: dict, hfov_deg: float, window: int = WINDOW, moving_m: float = MOVING_M) -> Collision | None:
    """The anatomy of one episode's collision, None when the episode had none."""
    if not bool(log["env_collision"]):
        return None
    robot, humans, actions = log["robot"], log["humans"], log["actions"]
    t = len(robot) - 1
    if humans.shape[1] == 0 or t < 1:
        return None
    dist = np.linalg.norm(humans[t] - robot[t, None, :2], axis=-1)
    j = int(np.nanargmin(dist))
    rel = _body_xy(robot[t], humans[t, j])
    t0 = max(t - window, 0)
    by_robot = by_human = 0.0
    for k in range(t0, t):
        gap = humans[k, j] - robot[k, :2]
        u = gap / max(float(np.linalg.norm(gap)), 1e-9)
        by_robot += float((robot[k + 1, :2] - robot[k, :2]) @ u)
        by_human -= float((humans[k + 1, j] - humans[k, j]) @ u)
    by_robot, by_human = max(by_robot, 0.0), max(by_human, 0.0)
    share = by_robot / (by_robot + by_human) if by_robot + by_human > 1e-9 else float("nan")
    return Collision(episode=str(log["episode_id"]), step=t, rel_xy=rel, bearing_deg=_bearing(robot[t], humans[t, j]),
                     moving=bool(np.hypot(*actions[t - 1, :2]) >= moving_m),
                     in_view=abs(_bearing(robot[t0], humans[t0, j])) <= hfov_deg / 2, robot_share=share)


def collisions(eval_dir: Path, hfov_deg: float) -> tuple[list[Collision], int]:
    """(the collisions of one method's run, its number of episodes)."""
    paths = sorted((Path(eval_dir) / "episodes").glob("*.npz"))
    found = [collision_of(load_log(p), hfov_deg) for p in paths]
    return [c for c in found if c is not None], len(paths)


def _count(n: int, total: int) -> str:
    return f"{n} ({100 * n / total:.0f}%)" if total else "0"


def anatomy_table(runs: dict[str, tuple[list[Collision], int]]) -> str:
    rows = []
    for m, (cs, n_ep) in runs.items():
        n = len(cs)
        shares = [c.robot_share for c in cs if np.isfinite(c.robot_share)]
        rows.append([LABELS.get(m, m), n_ep, _count(n, n_ep),
                     _count(sum(c.moving for c in cs), n), _count(sum(not c.moving for c in cs), n),
                     _count(sum(c.in_view for c in cs), n), _count(sum(abs(c.bearing_deg) > 90 for c in cs), n),
                     f"{np.median(shares):.2f}" if shares else "-",
                     f"{np.median([c.step for c in cs]):.0f}" if cs else "-"])
    return md_table(["method", "episodes", "collisions", "robot moving at contact", "robot standing / turning",
                     f"pedestrian in view {WINDOW} steps before", "contact from behind (bearing beyond ±90°)",
                     "median share of the gap closed by the robot", "median contact step"], rows)


def anatomy_figure(runs: dict[str, tuple[list[Collision], int]], hfov_deg: float, collision_m: float,
                   path: Path, dpi: int) -> str:
    """One panel per method: the colliding pedestrians in the robot's frame at contact."""
    pyplot = plt()
    fig, axes = pyplot.subplots(1, len(runs), figsize=(3.2 * len(runs), 3.4), squeeze=False)
    half = np.radians(hfov_deg / 2)
    for ax, (m, (cs, n_ep)) in zip(axes[0], runs.items()):
        r = 1.2
        ax.fill([0, r * np.cos(half), r * np.cos(half), 0], [0, r * np.sin(half), -r * np.sin(half), 0],
                color="0.85", zorder=0, label=f"camera FOV ({hfov_deg:.0f}°)")
        ax.plot([], [], "--", color="red", lw=1, label=f"contact ({collision_m} m)")
        ax.add_patch(pyplot.Circle((0, 0), collision_m, fill=False, color="red", ls="--", lw=1))
        ax.arrow(0, 0, 0.3, 0, head_width=0.06, color="k", zorder=3)
        col = COLOURS.get(m, "tab:purple")
        for moving, marker, lab in ((True, "o", "robot moving"), (False, "x", "robot standing / turning")):
            pts = np.array([c.rel_xy for c in cs if c.moving == moving]).reshape(-1, 2)
            ax.scatter(pts[:, 0], pts[:, 1], marker=marker, color=col, s=22, label=f"{lab} ({len(pts)})")
        ax.set_xlim(-0.8, 0.8), ax.set_ylim(-0.8, 0.8)
        ax.set_aspect("equal")
        ax.set_title(f"{LABELS.get(m, m)}: {len(cs)} collisions / {n_ep}", fontsize=8)
        ax.set_xlabel("ahead [m]", fontsize=7)
        ax.set_ylabel("left [m]", fontsize=7)
        ax.legend(fontsize=5.5, loc="lower left", framealpha=0.8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


def anatomy_section(eval_dirs: dict[str, Path], sim_cfg, fig_path: Path, dpi: int, what: str) -> tuple[list[str], str]:
    """Markdown lines of the section and the figure's file name."""
    hfov = sim_cfg.camera.hfov_deg
    runs = {m: collisions(d, hfov) for m, d in eval_dirs.items()}
    name = anatomy_figure(runs, hfov, sim_cfg.episode.collision_dist_m, fig_path, dpi)
    lines = [f"How the collisions of the {what} runs happened, from their episode logs (ours; the paper has no such "
             f"table). The pedestrian is the one nearest the robot at contact. 'Moving': the robot's commanded "
             f"translation at that step was at least {MOVING_M} m. 'In view': the pedestrian was inside the camera's "
             f"{hfov:.0f}° field of view {WINDOW} steps before contact. The share of the gap closed by the robot "
             "counts the robot's and the pedestrian's displacements along the line between them over those steps. "
             "A collision with the robot standing still and a low robot share is a pedestrian walking into it. "
             "Social-WM's safety check cannot flag it: a chunk without translation has nothing for the keep-out "
             "residual to cut.", "",
             anatomy_table(runs), "",
             f"![collision anatomy](figures/{name})", ""]
    return lines, name
