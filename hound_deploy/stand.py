"""The stand bundle: a real policy bundle whose module outputs zero action (hold the default pose).

Used by tests and by the runtime before trained policies exist. Written to ``policies/stand.pt``
by ``python -m hound_deploy.stand`` (see policies/README.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from hound_deploy import robot
from hound_deploy.bundle import Manifest, save
from hound_deploy.gait import PRESETS
from hound_deploy.interface import CONTROL_PERIOD_S
from hound_deploy.observation import DEFAULT_TERMS

DEFAULT_KP = np.tile([300.0, 300.0, 400.0], 4)
"""Joint PD stiffness [N·m/rad] per JOINT_NAMES (assumed: HOUND's gains are not public)."""
DEFAULT_KD = np.tile([6.0, 6.0, 8.0], 4)
"""Joint PD damping [N·m·s/rad] (assumed)."""


class StandPolicy(torch.nn.Module):
    """Zero action for observations of exactly ``obs_size`` columns: (B, obs_size) -> (B, 12)."""

    def __init__(self, obs_size: int, num_actions: int = 12) -> None:
        super().__init__()
        self.obs_size = obs_size
        self.num_actions = num_actions

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() != 2 or obs.size(1) != self.obs_size:
            raise RuntimeError(f"expected observations (B, {self.obs_size}), got {list(obs.shape)}")
        return torch.zeros(obs.size(0), self.num_actions, dtype=obs.dtype)


def stand_manifest(**overrides) -> Manifest:
    """The manifest of the stand bundle (defaults of the runtime); fields may be overridden."""
    fields = dict(
        joint_names=robot.JOINT_NAMES, default_pose=robot.NOMINAL_POSE.copy(), action_scale=0.25,
        action_clip=4.0, kp=DEFAULT_KP.copy(), kd=DEFAULT_KD.copy(), control_period=CONTROL_PERIOD_S,
        observation_terms=DEFAULT_TERMS, gait=PRESETS["trot"], normalizer="none",
        provenance={"tool": "hound_deploy.stand", "git_commit": None, "config_hash": None, "seed": None},
    )
    fields.update(overrides)
    return Manifest(**fields)


def write_stand_bundle(path: str | Path) -> Path:
    manifest = stand_manifest()
    return save(StandPolicy(manifest.observation_size), manifest, path)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Write the stand (zero-action) policy bundle.")
    parser.add_argument("-o", "--output", default="policies/stand.pt", help="bundle path (default %(default)s)")
    args = parser.parse_args(argv)
    print(f"wrote {write_stand_bundle(args.output)}")


if __name__ == "__main__":
    main()
