import pytest
import torch
from helpers import random_scenario
from tensordict import TensorDict

from local_flex.envs import FlexEnv, ObservationConfig
from local_flex.execution import ActorSpec, HomeController, save_actor
from local_flex.modules.actors import make_actor
from local_flex.scenario import SystemParams
from local_flex.training.replay import DemoMixReplay


def fake(n, value, n_homes=2):
    return TensorDict(
        {
            "x": torch.full((n,), float(value)),
            "agents": TensorDict({"action": torch.full((n, n_homes, 3), float(value))}, [n, n_homes]),
        },
        [n],
    )


def test_every_batch_has_the_exact_demonstration_share():
    replay = DemoMixReplay(100, demonstrations=fake(10, 1.0), demo_fraction=0.25, seed=0)
    replay.extend(fake(50, 0.0))
    for _ in range(20):
        batch = replay.sample(16)
        assert int(batch["is_demo"].sum()) == 4
        assert (batch["x"][batch["is_demo"]] == 1.0).all() and (batch["x"][~batch["is_demo"]] == 0.0).all()
        torch.testing.assert_close(
            batch["agents", "demo_action"][batch["is_demo"]], batch["agents", "action"][batch["is_demo"]]
        )
        assert (batch["agents", "demo_action"][~batch["is_demo"]] == 0).all()


def test_share_anneals_linearly_to_zero():
    replay = DemoMixReplay(100, demonstrations=fake(10, 1.0), demo_fraction=0.5, anneal_updates=4, seed=0)
    replay.extend(fake(50, 0.0))
    shares = []
    for _ in range(6):
        shares.append(int(replay.sample(8)["is_demo"].sum()))
        replay.anneal()
    assert shares == [4, 3, 2, 1, 0, 0]


def test_no_demonstrations_means_exploration_only_and_bad_values_raise():
    replay = DemoMixReplay(10, demonstrations=None, demo_fraction=0.5)
    replay.extend(fake(5, 0.0))
    assert not replay.sample(4)["is_demo"].any()
    with pytest.raises(ValueError, match="demo_fraction = 1.5"):
        DemoMixReplay(10, demo_fraction=1.5)
    with pytest.raises(ValueError, match="capacity = 0"):
        DemoMixReplay(0)


def test_state_dict_round_trip_continues_identically(tmp_path):
    def make():
        r = DemoMixReplay(20, demonstrations=fake(6, 1.0), demo_fraction=0.5, seed=3)
        r.extend(
            TensorDict(
                {"x": torch.arange(30.0), "agents": TensorDict({"action": torch.zeros(30, 2, 3)}, [30, 2])}, [30]
            )
        )
        return r

    a = make()
    a.sample(8)
    torch.save(a.state_dict(), tmp_path / "r.pt")
    b = make()
    b.load_state_dict(torch.load(tmp_path / "r.pt", weights_only=True))
    for _ in range(3):
        torch.testing.assert_close(a.sample(8)["x"], b.sample(8)["x"])


@pytest.mark.parametrize("mode", ["day_ahead", "hourly"])
def test_home_controller_equals_the_batched_policy(tmp_path, mode):
    torch.manual_seed(0)
    params = SystemParams(n_homes=4)
    observation = ObservationConfig(forecast=("grid_cost", "demand", "ev_plugged"))
    env = FlexEnv(random_scenario(params, 3, seed=0), params, mode=mode, observation=observation)
    obs = env.observations
    spec = env.full_action_spec_unbatched["agents", "action"]
    actor = make_actor(spec, obs.n_forecast, obs.horizon, obs.n_local, hidden=(16, 16))
    td = actor(env.reset())
    actor_spec = ActorSpec(
        mode=mode,
        n_steps=params.n_steps,
        n_channels=obs.n_forecast,
        horizon=obs.horizon,
        n_local=obs.n_local,
        kind="conv",
        conv_channels=5,
        hidden=(16, 16),
        forecast=obs.channels,
        local=obs.local_names,
    )
    path = save_actor(tmp_path / "actor.pt", actor, actor_spec)
    controller = HomeController.load(path)
    for day in range(3):
        for home in range(4):
            own = td["agents", "observation"][day, home]
            action = controller.act(own["forecast"], own["local"])
            torch.testing.assert_close(action, td["agents", "action"][day, home])
    with pytest.raises(ValueError, match="do not match"):
        controller.act(torch.zeros(2, 5), torch.zeros(obs.n_local))


def test_repeated_rows_are_saved_once_and_restored_bitwise():
    from local_flex.training.replay import deduplicated, restored

    distinct = torch.randn(40, 6, 24, generator=torch.Generator().manual_seed(0))
    column = distinct[torch.randint(0, 40, (600,), generator=torch.Generator().manual_seed(1))].clone()
    column[3, 0, 0], column[7, 1, 2] = -0.0, float("nan")  # bytes, not values, are compared
    saved = deduplicated(column)
    assert isinstance(saved, dict) and saved["rows"].shape[0] <= 42
    back = restored(saved)
    assert torch.equal(back.view(torch.int32), column.view(torch.int32))
    unique = torch.randn(100, 5)
    assert deduplicated(unique) is unique  # nothing repeats: kept as it is
