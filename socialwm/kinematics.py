"""Kinematics of body-frame action chunks, as the simulator executes them (one implementation for
the CVAE's report and evaluation and the planner's position cost)."""
from __future__ import annotations

import torch


def integrate_chunk(chunk: torch.Tensor, start=None) -> torch.Tensor:
    """Kinematic integration of body-frame actions as the simulator executes them (translate along
    the current heading, then turn): chunk (..., H, 3) physical -> poses (..., H+1, 3) (x, y [m],
    yaw [rad]) starting at `start` (..., 3), default the origin facing +x (the robot frame)."""
    chunk = torch.as_tensor(chunk)
    chunk = chunk if chunk.is_floating_point() else chunk.float()
    pose = torch.zeros(chunk.shape[:-2] + (3,), dtype=chunk.dtype, device=chunk.device) if start is None else \
        torch.as_tensor(start).to(chunk).expand(chunk.shape[:-2] + (3,))
    x, y, th = pose.unbind(-1)
    poses = [pose]
    for h in range(chunk.shape[-2]):
        fwd, lat, yaw = chunk[..., h, 0], chunk[..., h, 1], chunk[..., h, 2]
        c, s = torch.cos(th), torch.sin(th)
        x, y, th = x + c * fwd - s * lat, y + s * fwd + c * lat, th + yaw
        poses.append(torch.stack([x, y, th], dim=-1))
    return torch.stack(poses, dim=-2)
