import pytest
import torch
from helpers import random_scenario
from tensordict.nn import TensorDictSequential

from local_flex.envs import FlexEnv, ObservationConfig
from local_flex.modules.actors import make_actor
from local_flex.modules.critics import agent_input_size, make_agent_critic
from local_flex.modules.mixers import make_mixer
from local_flex.objectives.facmac import FACMACLoss
from local_flex.scenario import SystemParams
from local_flex.training.replay import mark
from local_flex.training.setup import transitions

N = 3


def build(mode="hourly", beta=0.1, supervised=1.0, q_filter=False, mixer="qmix", seed=0):
    torch.manual_seed(seed)
    params = SystemParams(n_homes=N)
    env = FlexEnv(
        random_scenario(params, 4, seed=1),
        params,
        mode=mode,
        observation=ObservationConfig(forecast=("grid_cost", "demand")),
    )
    obs = env.observations
    spec = env.full_action_spec_unbatched["agents", "action"]
    actor = make_actor(spec, obs.n_forecast, obs.horizon, obs.n_local, hidden=(32,))
    a_numel = int(spec.shape[1:].numel())
    critic = make_agent_critic(N, agent_input_size(obs.n_forecast, obs.horizon, obs.n_local, a_numel), hidden=(32,))
    value = TensorDictSequential(critic, make_mixer(mixer, obs.state_size, N, embed_dim=8))
    loss = FACMACLoss(actor, value, hysteresis_beta=beta, supervised_coef=supervised, q_filter=q_filter)
    loss.make_value_estimator(gamma=0.9)
    steps = 1 if mode == "day_ahead" else 3
    batch = mark(transitions(env, actor, steps), demo=False)
    return loss, batch


def test_value_target_uses_the_target_networks():
    loss, batch = build("hourly")
    assert not batch["next", "terminated"].all()
    before = float(loss.loss_value(batch.clone())[0])
    with torch.no_grad():
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.5)
    changed = float(loss.loss_value(batch.clone())[0])
    assert changed != pytest.approx(before)
    # The online actor's parameters play no part in the target.
    with torch.no_grad():
        for p in loss.actor_network_params.values(True, True):
            p.add_(0.5)
    assert float(loss.loss_value(batch.clone())[0]) == pytest.approx(changed)


def test_day_ahead_target_is_the_reward():
    loss, batch = build("day_ahead")
    assert batch["next", "terminated"].all()
    torch.testing.assert_close(loss._target_value(batch), batch["next", "reward"].squeeze(-1))


def test_actor_gradient_flows_through_the_mixer_and_not_into_the_critic():
    loss, batch = build("day_ahead")
    actor_loss, _ = loss.loss_actor(batch.clone())
    actor_loss.backward()
    actor_params = [p for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    actor_grads = [p.grad for p in actor_params]
    assert all(g is not None for g in actor_grads) and any(g.abs().sum() > 0 for g in actor_grads)
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in loss.value_network_params.values(True, True))
    first = [g.clone() for g in actor_grads]
    # Change only the mixer: the actor's gradient changes, so it passes through the mixer.
    for p in actor_params:
        p.grad = None
    with torch.no_grad():
        for key, p in loss.value_network_params.items(True, True):
            if key[:2] == ("module", "1"):  # the mixer of TensorDictSequential(critic, mixer)
                p.mul_(2.0)
    loss.loss_actor(batch.clone())[0].backward()
    second = [p.grad for p in actor_params]
    assert any(not torch.allclose(a, b) for a, b in zip(first, second))


def _q_tot(loss, batch):
    td = batch.select(*loss.value_network.in_keys).clone()
    with loss.value_network_params.to_module(loss.value_network):
        return loss.value_network(td)["state_action_value"].squeeze(-1).detach()


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_hysteresis_scales_negative_td_errors_only(sign):
    loss_h, batch = build("day_ahead", beta=0.1)
    loss_plain, _ = build("day_ahead", beta=None)
    q = _q_tot(loss_h, batch)
    batch["next", "reward"] = (q + sign * 0.5).unsqueeze(-1)
    hysteretic = float(loss_h.loss_value(batch.clone())[0])
    plain = float(loss_plain.loss_value(batch.clone())[0])
    assert plain == pytest.approx(0.25, rel=1e-4)
    assert hysteretic == pytest.approx(plain if sign > 0 else 0.1 * plain, rel=1e-4)


def test_supervised_term_is_zero_without_demonstrations_and_pulls_towards_them():
    loss, batch = build("day_ahead", supervised=1.0)
    assert float(loss.loss_supervised(batch)[0]) == 0.0
    demo = torch.rand_like(batch["agents", "action"])
    demo[..., 0] = 2 * demo[..., 0] - 1
    batch["agents", "demo_action"] = demo
    batch["is_demo"] = torch.ones(batch.batch_size, dtype=torch.bool)
    params = list(loss.actor_network_params.values(True, True))
    opt = torch.optim.Adam(params, lr=1e-2)
    first = float(loss.loss_supervised(batch)[0])
    for _ in range(30):
        opt.zero_grad()
        loss.loss_supervised(batch)[0].backward()
        opt.step()
    assert float(loss.loss_supervised(batch)[0]) < 0.5 * first


def test_q_filter_drops_demonstrations_the_critic_values_less():
    loss, batch = build("day_ahead", supervised=1.0, q_filter=True)
    batch["agents", "demo_action"] = batch["agents", "action"].clone()
    batch["is_demo"] = torch.ones(batch.batch_size, dtype=torch.bool)
    # Demonstrations equal to the actor's own action are never strictly better: all filtered out.
    td_actor, q_actor = loss._actor_pass(batch)
    batch["agents", "demo_action"] = td_actor["agents", "action"].detach()
    value, share = loss.loss_supervised(batch)
    assert float(share) == 0.0 and float(value) == 0.0


def test_losses_have_separate_terms_and_leave_the_input_alone():
    loss, batch = build("day_ahead")
    keys = set(batch.keys(True, True))
    out = loss(batch)
    assert {"loss_value", "loss_actor", "loss_supervised"} <= set(out.keys())
    assert set(batch.keys(True, True)) - keys <= {"td_error"}
    with pytest.raises(ValueError):
        loss.set_keys(not_a_key="x")
    with pytest.raises(ValueError, match="hysteresis_beta"):
        build(beta=1.5)


@pytest.mark.parametrize("mixer", ["qmix", "qmix_hyper2", "vdn"])
def test_every_mixer_trains(mixer):
    loss, batch = build("day_ahead", mixer=mixer)
    out = loss(batch)
    (out["loss_value"] + out["loss_actor"]).backward()
