"""Resume continues exactly the run it names: a checkpoint file is that file, a run folder its newest intact
checkpoint; safe overrides are applied and recorded, others refused in one line; logs go into the resumed run and
no other folder is made; a checkpoint of another fleet is refused naming both values; failed runs are marked."""

import json
import logging

import pytest
import torch

from local_flex.training.checkpoint import decode, encode
from local_flex.training.runs import FAILED, RUNNING, JobError, run_trainer

SHORT = ["preset=quick", "train.iterations=6", "train.checkpoint_every=2", "train.eval_every=3", "train.keep_last=3"]


def train(tmp_path, name, *overrides):
    return run_trainer("facmac", [*SHORT, f"cache_dir={tmp_path / 'cache'}", *overrides], tmp_path / name)


def resume(target, *overrides):
    return run_trainer("facmac", [f"resume={target}", *overrides], None)


def actor(folder):
    return torch.load(folder / "actor.pt", weights_only=True)["state_dict"]


def assert_same_actor(a, b):
    for key in a:
        assert torch.equal(a[key], b[key]), key


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """An uninterrupted run of 6 iterations (checkpoints 2, 4, 6 kept)."""
    tmp = tmp_path_factory.mktemp("whole")
    results = train(tmp, "run")
    return tmp / "run", results


def test_safe_overrides_are_applied_and_recorded(tmp_path, whole):
    train(tmp_path, "short", "train.iterations=4")
    results = resume(tmp_path / "short", "train.iterations=6")
    assert results["updates"] == whole[1]["updates"]
    assert_same_actor(actor(whole[0]), actor(tmp_path / "short"))
    assert results["resumes"][0]["overrides"] == ["train.iterations=6"]
    assert results["resumes"][0]["checkpoint"] == "iteration_000004.pt"
    assert "iterations: 6" in (tmp_path / "short" / "config.yaml").read_text()


def test_unsafe_overrides_are_refused_in_one_line_and_nothing_changes(tmp_path, whole):
    train(tmp_path, "run", "train.stop_after_iterations=2")
    before = sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "run").rglob("*"))
    for override, key in (("seed=3", "seed"), ("algo.gamma=0.5", "algo.gamma"), ("preset=paper", "preset")):
        with pytest.raises(JobError, match=f"^{key} cannot change when resuming") as info:
            resume(tmp_path / "run", override)
        assert "\n" not in str(info.value)
    assert sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "run").rglob("*")) == before


def test_a_checkpoint_file_resumes_from_exactly_that_file(tmp_path, whole):
    train(tmp_path, "run")
    results = resume(tmp_path / "run" / "checkpoints" / "iteration_000002.pt")
    assert results["resumes"][-1]["checkpoint"] == "iteration_000002.pt" and results["resumes"][-1]["iteration"] == 2
    assert_same_actor(actor(whole[0]), actor(tmp_path / "run"))


def test_a_damaged_newest_checkpoint_falls_back_to_the_intact_one(tmp_path, whole, caplog):
    train(tmp_path, "run", "train.stop_after_iterations=4")
    newest = tmp_path / "run" / "checkpoints" / "iteration_000004.pt"
    newest.write_bytes(newest.read_bytes()[:5000])
    with caplog.at_level(logging.WARNING):
        results = resume(tmp_path / "run")
    assert "iteration_000004.pt" in caplog.text and results["resumes"][-1]["checkpoint"] == "iteration_000002.pt"
    assert_same_actor(actor(whole[0]), actor(tmp_path / "run"))


def test_no_stray_folder_and_the_log_goes_into_the_resumed_run(tmp_path):
    root = tmp_path / "outputs"
    overrides = [*SHORT, f"cache_dir={tmp_path / 'cache'}", f"output.root={root}", "train.stop_after_iterations=2"]
    run_trainer("facmac", overrides, None)
    (folder,) = (root / "facmac").iterdir()
    assert folder.name.endswith("_facmac+demos_n3_seed0") and (folder / RUNNING).exists()
    assert not (folder / "results.json").exists()  # a stopped run is not a finished one
    resume(folder)
    assert list((root / "facmac").iterdir()) == [folder]
    assert "resuming" in (folder / "run.log").read_text()
    assert (folder / "results.json").exists() and not (folder / RUNNING).exists()
    assert json.loads((folder / "resumes.json").read_text())[0]["iteration"] == 2


def test_a_checkpoint_of_another_fleet_is_refused_naming_both_values(tmp_path):
    train(tmp_path, "run", "train.stop_after_iterations=2")
    path = tmp_path / "run" / "checkpoints" / "iteration_000002.pt"
    state = decode(path.read_bytes(), str(path))
    state["signature"]["n_homes"] = 5
    path.write_bytes(encode(state))
    with pytest.raises(JobError, match="n_homes 5 in the checkpoint, 3 in the config"):
        resume(tmp_path / "run")


def test_missing_targets_are_one_line(tmp_path):
    with pytest.raises(JobError, match="no such run folder or checkpoint file"):
        resume(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(JobError, match="no intact checkpoint"):
        resume(tmp_path / "empty")


def test_a_failed_run_is_marked_failed_and_has_no_results(tmp_path, monkeypatch):
    import local_flex.training.builders

    def broken(*args, **kwargs):
        raise RuntimeError("injected failure")

    monkeypatch.setattr("trainers.facmac.build_learner", broken)
    with pytest.raises(RuntimeError, match="injected failure"):
        train(tmp_path, "run")
    assert (tmp_path / "run" / FAILED).read_text().startswith("RuntimeError: injected failure")
    assert not (tmp_path / "run" / RUNNING).exists() and not (tmp_path / "run" / "results.json").exists()
    assert local_flex.training.builders.build_learner is not broken
    monkeypatch.undo()
    results = train(tmp_path, "run")  # the same folder runs again from scratch
    assert results["report"]["n_homes"] == 3 and not (tmp_path / "run" / FAILED).exists()


def test_keep_last_zero_removes_the_checkpoints_after_a_finished_run(tmp_path):
    results = train(tmp_path, "run", "train.keep_last=0")
    assert not list((tmp_path / "run" / "checkpoints").glob("*.pt"))
    assert [i for i, _ in results["checkpoint_bytes"]] == [2, 4, 6]


def test_torchrl_csv_logger_mirrors_metrics_csv_and_resumes_without_repeated_steps(tmp_path):
    train(tmp_path, "run", "train.stop_after_iterations=3", "train.checkpoint_every=2")
    resume(tmp_path / "run")  # continues from iteration 2: the rows of iteration 3 are dropped and logged again
    scalars = tmp_path / "run" / "logs" / "facmac+demos" / "scalars"
    steps = [int(line.split(",")[0]) for line in (scalars / "train" / "reward.csv").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5, 6]
    rows = [r.split(",") for r in (tmp_path / "run" / "metrics.csv").read_text().splitlines()[1:]]
    assert [int(step) for step, name, _ in rows if name == "train/reward"] == [1, 2, 3, 4, 5, 6]


def test_tensorboard_logger(tmp_path):
    pytest.importorskip("tensorboard")
    train(tmp_path, "run", "train.iterations=2", "logger.kind=tensorboard")
    assert list((tmp_path / "run" / "logs").rglob("events.out.tfevents.*"))
