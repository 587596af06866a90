"""The report's qualitative figures and videos, all drawn from artifacts.

- `HeldOut`: the validation split encoded once by the world model's projector (latents of every
  held-out frame), for the nominal-vs-realizable figure.
- `realizable_figure`: paper Fig. "qualitative": a held-out window where the keep-out gate cut the
  robot near a pedestrian; nominal chunk vs the ID-predicted realizable motion (top-down), the
  recorded future frames vs the nearest-neighbour frames of the imagined latents.
- `comparison_figure`: paper Fig. "qualitative comparison": one test episode, every method together.
- `failure_figure`: a Social-WM timeout with the most fallback (wait) steps.
- `latency_figure`: planning-step latency, ours and the paper's in separate groups.
- `episode_gif`: a small top-down animation of one episode log.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.kinematics import integrate_chunk
from socialwm.metrics import nearest_human_distance
from socialwm.report.eval import COLOURS, LABELS, load_log
from socialwm.report.figures import plt, save_figure

NOMINAL_C, REALIZABLE_C, PED_C = "tab:purple", "tab:orange", "gold"


def _walls(scene_id: str) -> np.ndarray:
    from socialwm.sim.scene import scene_from_id

    return scene_from_id(str(scene_id)).walls


def _draw_walls(ax, walls: np.ndarray, lw: float = 1.2) -> None:
    from matplotlib.collections import LineCollection

    ax.add_collection(LineCollection(walls, colors="0.3", linewidths=lw))


def outcome(log: dict) -> str:
    return "success" if bool(log["env_success"]) else "collision" if bool(log["env_collision"]) else "timeout"


# ------------------------------------------------------------------------------------------------
# held-out latents
# ------------------------------------------------------------------------------------------------
class HeldOut:
    """The val split's labels and its frames' latents z (F, M, D) per shard, under one world model."""

    def __init__(self, wm, collect_dir: Path, cache_dir: Path):
        from socialwm.wm.data import open_split

        self.wm, self.collect_dir = wm, Path(collect_dir)
        try:
            self.shards = open_split(collect_dir, cache_dir, "val", with_humans=True)
        except ValueError as err:
            from socialwm.errors import ArtifactError

            raise ArtifactError(str(err)) from None
        with torch.inference_mode():
            self.z = [torch.cat([wm.encode(torch.from_numpy(np.asarray(s.tokens[lo:lo + 512], np.float32))).float()
                                 for lo in range(0, len(s.tokens), 512)]) for s in self.shards]
        with np.load(self.collect_dir / self.shards[0].file) as z:
            self.has_scene = "scene" in z.files

    def episode_of(self, k: int, frame: int) -> int:
        return int(np.searchsorted(self.shards[k].ep_frame_start, frame, side="right") - 1)

    def frame(self, k: int, i: int) -> np.ndarray:
        from socialwm.collect import decode_jpeg_rgb

        path = self.collect_dir / self.shards[k].file
        if not hasattr(self, "_jpeg"):
            self._jpeg = {}
        if k not in self._jpeg:
            with np.load(path) as z:
                self._jpeg[k] = (z["frames_jpeg"], z["frame_offsets"], z["scene"])
        jpeg, offsets, _ = self._jpeg[k]
        return decode_jpeg_rgb(jpeg, offsets, i, str(path))

    def scene(self, k: int, frame: int) -> str:
        self.frame(k, frame)
        return str(self._jpeg[k][2][self.episode_of(k, frame)])


# ------------------------------------------------------------------------------------------------
# (a) nominal vs realizable futures (paper Fig. "qualitative")
# ------------------------------------------------------------------------------------------------
def pick_blocked_windows(held: HeldOut, n: int, gate_m: float, near_m: float = 1.5) -> list[tuple[int, int]]:
    """Up to n (shard, start) windows of T+H frames, one per episode: the gate cut the chunk's
    translation, and at the current frame the nearest pedestrian is outside the keep-out (>= gate_m)
    but within near_m, so that the nominal chunk itself runs into it. Rule: most blocked steps in
    the chunk first, then the longest nominal translation."""
    from socialwm.wm.data import Windows

    t, h = held.wm.cfg.history_len, held.wm.cfg.horizon_len
    cands = []
    for k, s in enumerate(held.shards):
        w = Windows([s], t + h)
        if not len(w):
            continue
        starts = w.index[:, 1]
        now = starts + t - 1
        n_blocked = np.stack([s.blocked[now + j] for j in range(h)], 1).sum(1)
        d = nearest_human_distance(s.robot[now], s.humans[now])
        reach = sum(np.linalg.norm(s.nominal[now + j, :2], axis=-1) for j in range(h))
        ok = (n_blocked > 0) & (d >= gate_m) & (d < near_m)
        cands += [(-int(b), -float(r), k, int(st)) for b, r, st in zip(n_blocked[ok], reach[ok], starts[ok])]
    picked, seen = [], set()
    for _, _, k, st in sorted(cands):
        ep = (k, held.episode_of(k, st))
        if ep not in seen:
            seen.add(ep)
            picked.append((k, st))
        if len(picked) == n:
            break
    return picked


@torch.inference_mode()
def imagine_window(held: HeldOut, k: int, start: int, pool: int = 0) -> dict:
    """Roll the recorded nominal chunk out from the window's real context; the ID head's realizable
    actions on the imagined transitions; nearest-neighbour val frames of the imagined latents
    (L2 over the flattened M x D latent, frames of the window's own episode excluded)."""
    wm, s, z = held.wm, held.shards[k], held.z[k]
    t, h = wm.cfg.history_len, wm.cfg.horizon_len
    now = start + t - 1
    a_ctx = torch.from_numpy(s.nominal[start:now])[None]
    chunk = torch.from_numpy(s.nominal[now:now + h])[None]
    z_future = wm.rollout(z[start:start + t][None], a_ctx, chunk)                       # (1, H, M, D)
    z_prev = torch.cat([z[now][None, None], z_future[:, :-1]], dim=1)
    realizable, _ = wm.inverse(z_prev, z_future)                                         # (1, H, 3)
    resid = wm.residual(chunk, z_prev, z_future)[0].numpy()
    pose = torch.from_numpy(s.robot[now].astype(np.float32))
    nominal_xy = integrate_chunk(chunk[0], pose).numpy()
    realizable_xy = integrate_chunk(realizable[0], pose).numpy()
    # nearest neighbours over the pool of val frames
    ep = held.episode_of(k, now)
    pool_z, pool_id = [], []
    for j, (_, zj) in enumerate(zip(held.shards, held.z)):
        keep = np.ones(len(zj), bool)
        if j == k:
            keep[s.ep_frame_start[ep]:s.ep_frame_start[ep + 1]] = False
        idx = np.flatnonzero(keep)
        pool_z.append(zj[idx].flatten(1))
        pool_id.append(np.stack([np.full(len(idx), j), idx], 1))
    pool_z, pool_id = torch.cat(pool_z), np.concatenate(pool_id)
    if pool and len(pool_z) > pool:
        sel = np.sort(np.random.default_rng(0).choice(len(pool_z), pool, replace=False))
        pool_z, pool_id = pool_z[sel], pool_id[sel]
    nn = torch.cdist(z_future[0].flatten(1), pool_z).argmin(dim=1).numpy()
    return dict(shard=k, now=now, h=h, chunk=chunk[0].numpy(), realizable=realizable[0].numpy(), resid=resid,
                nominal_xy=nominal_xy, realizable_xy=realizable_xy, actual=s.robot[now:now + h + 1],
                humans=s.humans[now:now + h + 1], blocked=s.blocked[now:now + h], neighbours=pool_id[nn],
                scene=held.scene(k, now), episode=int(s.episode_id[ep]), step=int(now - s.ep_frame_start[ep]))


def realizable_figure(held: HeldOut, windows: list[tuple[int, int]], sim_cfg, path: Path, dpi: int,
                      pool: int = 0) -> tuple[str, list[dict]]:
    """One row per window: top-down (left), recorded future frames over nearest-neighbour frames of
    the imagined latents (right)."""
    pyplot = plt()
    h = held.wm.cfg.horizon_len
    cols = min(h, 8)
    examples = [imagine_window(held, k, st, pool) for k, st in windows]
    fig = pyplot.figure(figsize=(3.3 + 1.25 * cols, 2.9 * len(examples)))
    grid = fig.add_gridspec(2 * len(examples), cols + 2, width_ratios=[2.6, 0.15] + [1] * cols)
    r_robot, r_col, r_gate = sim_cfg.robot.radius_m, sim_cfg.episode.collision_dist_m, sim_cfg.gate.distance_m
    r_human = sim_cfg.humans.radius_m
    for i, ex in enumerate(examples):
        ax = fig.add_subplot(grid[2 * i:2 * i + 2, 0])
        _draw_walls(ax, _walls(ex["scene"]))
        p0 = ex["actual"][0]
        first = True
        for j in range(ex["humans"].shape[1]):
            hp = ex["humans"][:, j]
            if np.isnan(hp[0]).any():
                continue
            ax.add_patch(pyplot.Circle(hp[0], r_col, color=PED_C, alpha=0.25, lw=0,
                                       label=f"pedestrian safety region ({r_col} m)" if first else None))
            ax.add_patch(pyplot.Circle(hp[0], r_gate, fill=False, ls="--", color="goldenrod", lw=0.8,
                                       label=f"keep-out gate ({r_gate} m, collection)" if first else None))
            ax.add_patch(pyplot.Circle(hp[0], r_human, color="goldenrod", alpha=0.9, lw=0,
                                       label="pedestrian" if first else None))
            ax.plot(hp[:, 0], hp[:, 1], "-", color="saddlebrown", lw=0.8, alpha=0.7,
                    label="pedestrian over the chunk" if first else None)
            first = False
        ax.add_patch(pyplot.Circle(p0[:2], r_robot, fill=False, color="k", lw=1.5, label="robot start"))
        ax.plot(ex["actual"][:, 0], ex["actual"][:, 1], ":", color="k", lw=1.2, zorder=3, label="recorded (gate-cut)")
        ax.plot(ex["nominal_xy"][:, 0], ex["nominal_xy"][:, 1], "-o", color=NOMINAL_C, lw=2, ms=3.5, zorder=4,
                label="nominal chunk")
        ax.plot(ex["realizable_xy"][:, 0], ex["realizable_xy"][:, 1], "--s", color=REALIZABLE_C, lw=2, ms=3.5, zorder=5,
                label="ID-predicted realizable")
        span = max(1.6, float(np.abs(ex["nominal_xy"][:, :2] - p0[:2]).max()) + 0.8)
        ax.set_xlim(p0[0] - span, p0[0] + span), ax.set_ylim(p0[1] - span, p0[1] + span)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.set_title(f"val episode {ex['episode']} ({ex['scene']}), step {ex['step']}: "
                     f"{int(ex['blocked'].sum())}/{h} gate-cut\n"
                     f"residual per step: " + ", ".join(f"{r:.2f}" for r in ex["resid"][:cols]), fontsize=7)
        if i == len(examples) - 1:
            handles, labels = ax.get_legend_handles_labels()
        for c in range(cols):
            top, bottom = fig.add_subplot(grid[2 * i, c + 2]), fig.add_subplot(grid[2 * i + 1, c + 2])
            top.imshow(held.frame(ex["shard"], ex["now"] + 1 + c))
            nk, ni = ex["neighbours"][c]
            bottom.imshow(held.frame(int(nk), int(ni)))
            for a in (top, bottom):
                a.set_xticks([]), a.set_yticks([])
            top.set_title(f"t+{c + 1}" + (" (cut)" if ex["blocked"][c] else ""), fontsize=7)
            if c == 0:
                top.set_ylabel("recorded", fontsize=7)
                bottom.set_ylabel("WM (NN)", fontsize=7)
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=6.5, frameon=False, bbox_to_anchor=(0.5, -0.01))
    fig.subplots_adjust(wspace=0.05, hspace=0.7, bottom=0.12 / len(examples) + 0.03)
    return save_figure(fig, path, dpi=dpi), examples


# ------------------------------------------------------------------------------------------------
# (b) closed-loop comparison, (c) failure case
# ------------------------------------------------------------------------------------------------
def pick_comparison_episode(eval_dirs: dict[str, Path]) -> tuple[str, str]:
    """(episode id, the rule it met). Rule, in order: a baseline collided and Social-WM did not;
    else Social-WM did not collide; else any. Within the first tier met: the closest approach of a
    baseline to a human."""
    ids = sorted(set.intersection(*[{p.stem for p in (d / "episodes").glob("*.npz")} for d in eval_dirs.values()]))
    rows = []
    for eid in ids:
        logs = {m: load_log(d / "episodes" / f"{eid}.npz") for m, d in eval_dirs.items()}
        if logs["social_wm"]["humans"].shape[1] == 0:
            continue
        base = [m for m in logs if m != "social_wm"]
        closest = min([nearest_human_distance(logs[m]["robot"], logs[m]["humans"]).min() for m in base] or [np.inf])
        base_hit = any(bool(logs[m]["env_collision"]) for m in base)
        ours_hit = bool(logs["social_wm"]["env_collision"])
        tier = 0 if base_hit and not ours_hit else 1 if not ours_hit else 2
        rows.append((tier, closest, eid))
    if not rows:
        return ids[0], "no episode with pedestrians"
    tier, _, eid = min(rows)
    rule = ["a baseline collided, Social-WM did not", "Social-WM did not collide", "every method collided"][tier]
    return eid, rule + "; among those, the baselines' closest approach to a pedestrian"


def comparison_figure(eval_dirs: dict[str, Path], eid: str, sim_cfg, path: Path, dpi: int) -> str:
    pyplot = plt()
    logs = {m: load_log(d / "episodes" / f"{eid}.npz") for m, d in eval_dirs.items()}
    fig, (ax, ax_d) = pyplot.subplots(1, 2, figsize=(10, 4.6), gridspec_kw={"width_ratios": [1.1, 1]})
    first = next(iter(logs.values()))
    _draw_walls(ax, _walls(first["scene"]))
    if "route" in first:
        ax.plot(first["route"][:, 0], first["route"][:, 1], ":", color="k", lw=0.8, label="reference route")
    pts = [first["goal"][None]]
    r_col, r_ps = sim_cfg.episode.collision_dist_m, sim_cfg.episode.personal_space_m
    for m, log in logs.items():
        c = COLOURS.get(m, "tab:purple")
        robot, dist = log["robot"], nearest_human_distance(log["robot"], log["humans"])
        pts.append(robot[:, :2])
        ax.plot(robot[:, 0], robot[:, 1], color=c, lw=1.8,
                label=f"{LABELS.get(m, m)} ({outcome(log)}, {len(robot) - 1} steps)")
        i = int(np.argmin(dist))
        ax.add_patch(pyplot.Circle(robot[i, :2], sim_cfg.robot.radius_m, color=c, alpha=0.5))
        hj = int(np.nanargmin(np.linalg.norm(log["humans"][i] - robot[i, :2], axis=-1)))
        hp = log["humans"][:i + 1, hj]
        ax.plot(hp[:, 0], hp[:, 1], "--", color=c, lw=0.8, alpha=0.6)
        ax.add_patch(pyplot.Circle(hp[-1], sim_cfg.humans.radius_m, color="0.45", ec=c, lw=1.2))
        ax.add_patch(pyplot.Circle(hp[-1], r_col, fill=False, color=c, ls="--", lw=1))
        if bool(log["env_collision"]):
            ax.plot(*robot[-1, :2], "x", color="red", ms=11, mew=2.5)
        steps = np.arange(len(dist))
        ax_d.plot(steps, np.minimum(dist, 6.0), color=c, lw=1.4, label=LABELS.get(m, m))
        if "fallback" in log and log["fallback"].any():
            f = np.flatnonzero(log["fallback"])
            ax_d.plot(f, np.minimum(dist[f], 6.0), "|", color=c, ms=8,
                      label=f"{LABELS.get(m, m)} waited (no admissible)")
    ax.plot(*first["robot"][0, :2], "s", color="k", ms=5, label="start")
    ax.plot(*first["goal"], "*", color="gold", mec="k", ms=13, label="goal")
    pts = np.concatenate(pts)
    lo, hi = pts.min(0) - 1.0, pts.max(0) + 1.0
    ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.legend(fontsize=6.5, loc="best", framealpha=0.8)
    ax.set_title(f"{eid}: coloured disc = each robot at its closest approach; grey disc = that pedestrian then\n"
                 f"(dashed: its path so far and its {r_col} m collision radius)", fontsize=7)
    ax_d.axhline(r_col, color="red", lw=1, ls="--", label=f"collision ({r_col} m)")
    ax_d.axhline(r_ps, color="0.4", lw=1, ls=":", label=f"personal space ({r_ps} m)")
    ax_d.set_xlabel("step")
    ax_d.set_ylabel("distance to the nearest pedestrian [m] (clipped at 6)")
    ax_d.legend(fontsize=7)
    ax_d.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


def pick_failure_episode(eval_dir: Path) -> str | None:
    """The Social-WM timeout with the most fallback (no admissible candidate) steps, else None."""
    best = None
    for p in sorted((eval_dir / "episodes").glob("*.npz")):
        log = load_log(p)
        if outcome(log) != "timeout":
            continue
        waits = int(log["fallback"].sum()) if "fallback" in log else 0
        if best is None or waits > best[0]:
            best = (waits, p.stem)
    return None if best is None else best[1]


def failure_figure(eval_dir: Path, eid: str, sim_cfg, path: Path, dpi: int) -> tuple[str, dict]:
    pyplot = plt()
    log = load_log(eval_dir / "episodes" / f"{eid}.npz")
    robot, humans = log["robot"], log["humans"]
    fallback = log["fallback"] if "fallback" in log else np.zeros(len(robot) - 1, bool)
    fig = pyplot.figure(figsize=(10, 4.6))
    grid = fig.add_gridspec(3, 2, width_ratios=[1.1, 1])
    ax = fig.add_subplot(grid[:, 0])
    _draw_walls(ax, _walls(log["scene"]))
    for j in range(humans.shape[1]):
        ax.plot(humans[:, j, 0], humans[:, j, 1], color="0.6", lw=0.8, label="pedestrians" if j == 0 else None)
    if "route" in log:
        ax.plot(log["route"][:, 0], log["route"][:, 1], ":", color="k", lw=0.8, label="reference route")
    ax.plot(robot[:, 0], robot[:, 1], color=COLOURS["social_wm"], lw=1.6, label="Social-WM")
    f = np.flatnonzero(fallback)
    ax.scatter(robot[f, 0], robot[f, 1], s=10, color="k", zorder=3, label=f"waited ({len(f)} steps)")
    ax.plot(*robot[0, :2], "s", color="k", ms=5, label="start")
    ax.plot(*robot[-1, :2], "o", color=COLOURS["social_wm"], mec="k", ms=6, label="final pose")
    ax.plot(*log["goal"], "*", color="gold", mec="k", ms=13, label="goal")
    pts = np.concatenate([robot[:, :2], log["goal"][None]])
    lo, hi = pts.min(0) - 1.0, pts.max(0) + 1.0
    ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.legend(fontsize=6.5, loc="best", framealpha=0.8)
    ax.set_title(f"{eid}: timeout after {len(robot) - 1} steps", fontsize=8)
    dist_goal = np.linalg.norm(robot[:, :2] - log["goal"], axis=1)
    dist_h = nearest_human_distance(robot, humans)
    panels = [(dist_goal, "goal dist. [m]"), (np.minimum(dist_h, 6.0), "nearest ped. [m]")]
    if "n_admissible" in log:
        panels.append((log["n_admissible"], "admissible of K"))
    for r, (y, label) in enumerate(panels):
        a = fig.add_subplot(grid[r, 1])
        a.plot(np.arange(len(y)), y, color="k", lw=1)
        for s in np.flatnonzero(log["wall_contact"]):
            a.axvspan(s - 0.5, s + 0.5, color="0.6", alpha=0.12, lw=0)
        for s in f:
            a.axvspan(s - 0.5, s + 0.5, color="tab:red", alpha=0.5, lw=0)
        a.set_ylabel(label, fontsize=7)
        a.tick_params(labelsize=6)
        a.grid(alpha=0.3)
        if r == 1:
            a.axhline(sim_cfg.episode.collision_dist_m, color="red", ls="--", lw=0.8)
        if r == len(panels) - 1:
            a.set_xlabel("step (red: waited, no admissible candidate; grey: wall contact)", fontsize=7)
    fig.tight_layout()
    wall = log["wall_contact"]
    facts = dict(episode=eid, steps=len(robot) - 1, waits=int(len(f)), wall_contact_steps=int(wall.sum()),
                 final_goal_distance_m=float(dist_goal[-1]), geodesic_m=float(log["geodesic_length_m"]),
                 path_length_m=float(np.linalg.norm(np.diff(robot[:, :2], axis=0), axis=1).sum()),
                 min_human_distance_m=float(dist_h.min()) if np.isfinite(dist_h.min()) else None,
                 n_humans=int(humans.shape[1]))
    return save_figure(fig, path, dpi=dpi), facts


# ------------------------------------------------------------------------------------------------
# (d) latency
# ------------------------------------------------------------------------------------------------
def latency_figure(groups: list[tuple[str, list[tuple[str, float, float | None]], bool]], path: Path, dpi: int) -> str:
    """groups: (group label, [(bar label, median ms, p95 ms or None)], is_paper). Paper bars hatched."""
    pyplot = plt()
    labels, med, p95, colours, hatch = [], [], [], [], []
    palette = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown"]
    for g, (name, bars, is_paper) in enumerate(groups):
        for label, m, p in bars:
            labels.append(f"{label}\n[{name}]")
            med.append(m)
            p95.append(np.nan if p is None else p)
            colours.append("white" if is_paper else palette[g % len(palette)])
            hatch.append("///" if is_paper else "")
    fig, ax = pyplot.subplots(figsize=(7.5, 0.42 * len(labels) + 1.0))
    y = np.arange(len(labels))[::-1]
    bars = ax.barh(y, med, color=colours, edgecolor="k", hatch=None)
    for b, hh in zip(bars, hatch):
        b.set_hatch(hh)
    err = np.array(p95) - np.array(med)
    ok = np.isfinite(err)
    ax.errorbar(np.array(med)[ok], y[ok], xerr=[np.zeros(ok.sum()), np.maximum(err[ok], 0)], fmt="none", ecolor="k",
                capsize=3, lw=1)
    top = np.nanmax(np.concatenate([med, p95])) if len(med) else 1.0
    for yy, m, p in zip(y, med, p95):
        ax.text((p if np.isfinite(p) else m) + 0.01 * top, yy, f"{m:.1f}" + (f" / {p:.1f}" if np.isfinite(p) else ""),
                va="center", fontsize=7)
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_xlim(0, 1.2 * top)
    ax.set_xlabel("planning-step latency [ms]: median (bar) / p95 (whisker); hatched = paper's published")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


# ------------------------------------------------------------------------------------------------
# (e) videos
# ------------------------------------------------------------------------------------------------
def episode_gif(log: dict, sim_cfg, path: Path, title: str, fps: int, max_frames: int, size_px: int,
                colour: str = "tab:red") -> dict:
    """Top-down animation of one episode log: walls, goal, robot (disc, heading, path so far), humans
    with their collision circles. Longer episodes are subsampled to max_frames. Returns facts."""
    from PIL import Image

    pyplot = plt()
    robot, humans = log["robot"], log["humans"]
    n = len(robot)
    frames_idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    dpi = 80
    fig, ax = pyplot.subplots(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.90)
    _draw_walls(ax, _walls(log["scene"]), lw=1.0)
    if "route" in log:
        ax.plot(log["route"][:, 0], log["route"][:, 1], ":", color="0.5", lw=0.8)
    ax.plot(*log["goal"], "*", color="gold", mec="k", ms=10)
    pts = np.concatenate([robot[:, :2], log["goal"][None]])
    lo, hi = pts.min(0) - 1.5, pts.max(0) + 1.5
    span, mid = max(hi - lo) / 2, (lo + hi) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span), ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_aspect("equal")
    ax.set_xticks([]), ax.set_yticks([])
    path_line, = ax.plot([], [], color=colour, lw=1.3)
    body = pyplot.Circle((0, 0), sim_cfg.robot.radius_m, color=colour, alpha=0.9)
    ax.add_patch(body)
    heading, = ax.plot([], [], color="k", lw=1.2)
    peds = [pyplot.Circle((0, 0), sim_cfg.humans.radius_m, color="0.35") for _ in range(humans.shape[1])]
    rings = [pyplot.Circle((0, 0), sim_cfg.episode.collision_dist_m, fill=False, ls="--", color="0.35", lw=0.7)
             for _ in range(humans.shape[1])]
    for p in peds + rings:
        ax.add_patch(p)
    text = ax.set_title("", fontsize=7)
    images = []
    fallback = log.get("fallback")
    for i in frames_idx:
        x, y, th = robot[i]
        path_line.set_data(robot[:i + 1, 0], robot[:i + 1, 1])
        body.center = (x, y)
        heading.set_data([x, x + 0.4 * np.cos(th)], [y, y + 0.4 * np.sin(th)])
        for p, r, hp in zip(peds, rings, humans[i]):
            vis = bool(np.isfinite(hp).all())
            p.set_visible(vis), r.set_visible(vis)
            if vis:
                p.center = r.center = tuple(hp)
        waiting = fallback is not None and 0 < i <= len(fallback) and bool(fallback[i - 1])
        text.set_text(f"{title}\nstep {i}/{n - 1}" + ("  (waiting)" if waiting else ""))
        fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
    pyplot.close(fig)
    palette = images[len(images) // 2].quantize(colors=48, method=Image.Quantize.MEDIANCUT)
    frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    with io.atomic_path(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                       loop=0, optimize=True)
    return dict(file=Path(path).name, frames=len(frames), steps=n - 1, bytes=Path(path).stat().st_size)
