"""The worked example of docs/training.md "Adding a loss": one new loss class and one registry line, and the
trainer runs it by name (the training loop has no algorithm branch)."""

import pytest
import torch

from local_flex.objectives.facmac import FACMACLoss
from local_flex.training.losses import LOSSES, LossEntry, factored_critic
from local_flex.training.runs import run_trainer


class ClippedTargetFACMACLoss(FACMACLoss):
    """FACMAC whose TD targets are clipped to ``[-target_clip, target_clip]`` (robust to rare, huge rewards)."""

    def __init__(self, *args, target_clip: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        self.target_clip = float(target_clip)

    def _target_value(self, tensordict):
        return super()._target_value(tensordict).clamp(-self.target_clip, self.target_clip)


def clipped_loss(actor, value, algo, action_spec, bootstrap=True):
    return ClippedTargetFACMACLoss(
        actor, value, hysteresis_beta=algo.hysteresis_beta, supervised_coef=algo.supervised_coef, bootstrap=bootstrap
    )


@pytest.fixture
def registered():
    LOSSES.add("facmac_clipped", LossEntry(value=factored_critic, make_loss=clipped_loss))
    yield
    LOSSES._entries.pop("facmac_clipped")


def test_a_new_loss_is_one_class_and_one_registry_line(tmp_path, registered, monkeypatch):
    targets = []
    real = ClippedTargetFACMACLoss._target_value

    def recorded(self, tensordict):
        value = real(self, tensordict)
        targets.append(value.detach())
        return value

    monkeypatch.setattr(ClippedTargetFACMACLoss, "_target_value", recorded)
    results = run_trainer(
        "facmac", ["preset=quick", "algo.loss=facmac_clipped", f"cache_dir={tmp_path / 'cache'}"], tmp_path / "run"
    )
    assert results["method"] == "facmac_clipped+demos" and targets
    assert float(torch.cat(targets).abs().max()) <= 1.0
