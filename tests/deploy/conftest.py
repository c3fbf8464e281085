import pytest
import torch

from hound_deploy import bundle
from hound_deploy.stand import stand_manifest


class NanAfterStart(torch.nn.Module):
    """Valid at load (zero observation -> zero action), NaN on any real observation."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(obs.size(0), 12)
        if bool(obs.abs().sum() > 0):
            out = out + float("nan")
        return out


@pytest.fixture(scope="session")
def nan_bundle(tmp_path_factory):
    return bundle.save(NanAfterStart(), stand_manifest(), tmp_path_factory.mktemp("nan") / "nan.pt")
