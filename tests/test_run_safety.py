"""Files that are safe to open and run folders that survive a crash.

- Every file the package reads (agents, checkpoints, VAE weights, buffers, datasets) is read
  without pickle: a file carrying a pickled payload is refused and the payload never runs.
- A run folder after a failure at any step of a checkpoint's save (a kill, a full disk)
  resumes and then equals the uninterrupted run; model.pt is never older than the checkpoint;
  a second process on the same folder is refused.
"""

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from agent_envs import Reach1D
from drlurban.agents import agent_file, evaluate, load, run_folder, train
from drlurban.agents.run_folder import RunFolder, RunFolderBusy, committed_step
from test_agents_loop import assert_same_weights, curve, tiny_run, weights

torch.set_num_threads(1)


class Payload:
    """Unpickling this writes the file `marker`: code run by opening a file."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def poisoned(path: Path, marker: Path, **fields) -> Path:
    torch.save({"format": agent_file.FORMAT, "format_version": 1, "payload": Payload(marker), **fields}, path)
    return path


def test_poisoned_agent_file_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "ran"
    path = poisoned(tmp_path / "model.pt", marker, algo="sac")
    with pytest.raises(agent_file.UnsafeFile, match="pickle"):
        load(path)
    with pytest.raises(agent_file.UnsafeFile):
        evaluate(path, Reach1D, episodes=1)
    assert not marker.exists()


def test_poisoned_checkpoint_is_refused_on_resume(tmp_path):
    marker = tmp_path / "ran"
    run = tiny_run("sac", tmp_path / "r", 60)
    state = run / "checkpoints" / (run / "CHECKPOINT").read_text() / "state.pt"
    poisoned(state, marker)
    with pytest.raises(agent_file.UnsafeFile, match="training checkpoint"):
        tiny_run("sac", run, 120, resume=True)
    assert not marker.exists()


def test_poisoned_vae_weights_and_buffer_are_refused(tmp_path):
    from drlurban.vae import load_weights

    marker = tmp_path / "ran"
    torch.save({"encoder": Payload(marker)}, tmp_path / "vae.pt")
    with pytest.raises(Exception):
        load_weights(tmp_path / "vae.pt")
    run = tiny_run("sac", tmp_path / "r", 60)  # a committed checkpoint's replay buffer with a pickled payload
    buffer = run / "checkpoints" / (run / "CHECKPOINT").read_text() / "buffer.npz"
    with np.load(buffer) as data:
        arrays = {k: data[k] for k in data.files}
    np.savez(buffer, **{**arrays, "rewards": np.array([Payload(marker)], dtype=object)})
    with pytest.raises(ValueError, match="buffer.npz"):
        tiny_run("sac", run, 120, resume=True)
    assert not marker.exists()


def test_old_agent_format_names_the_conversion(tmp_path):
    import gymnasium as gym

    torch.save({"algo": "sac", "observation_space": gym.spaces.Box(-1, 1, (3,)), "nets": {}}, tmp_path / "old.pt")
    with pytest.raises(agent_file.UnsafeFile):
        load(tmp_path / "old.pt")
    torch.save({"algo": "sac", "nets": {}}, tmp_path / "plain_old.pt")
    with pytest.raises(ValueError, match="convert_agent_files"):
        load(tmp_path / "plain_old.pt")


def test_saved_agent_is_plain_data_with_metadata(tmp_path):
    run = tiny_run("td3", tmp_path / "r", 60)
    data = torch.load(run / "model.pt", weights_only=True)
    assert data["algo"] == "td3" and data["step"] == 60 and data["package_version"]
    assert data["action_space"]["type"] == "Box" and data["observation_space"]["shape"] == [2]


# -- crash consistency ------------------------------------------------------------------------
class Crash(OSError):
    pass


def fail_on_second_commit(monkeypatch, target: str):
    """Makes `target` (one step of RunFolder.commit) raise during the run's second commit."""
    calls = {"commit": 0}
    original_commit = RunFolder.commit

    def commit(self, *args, **kwargs):
        calls["commit"] += 1
        return original_commit(self, *args, **kwargs)

    monkeypatch.setattr(RunFolder, "commit", commit)
    module, name = {
        "state": (run_folder.torch, "save"),
        "buffer": (run_folder.np, "savez"),
        "model": (run_folder.agent_file, "save"),
        "rename": (run_folder.os, "rename"),
        "pointer": (run_folder, "write_file_atomically"),
        "refresh": (RunFolder, "_clean_up"),
    }[target]
    original = getattr(module, name)

    def failing(*args, **kwargs):
        if calls["commit"] == 2:
            if target == "pointer" and not str(args[0]).endswith("CHECKPOINT"):
                return original(*args, **kwargs)
            raise Crash(errno.ENOSPC, "No space left on device")
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, failing)


@pytest.mark.parametrize("target", ["state", "buffer", "model", "rename", "pointer", "refresh"])
def test_a_failed_save_resumes_exactly(target, tmp_path, monkeypatch):
    whole = tiny_run("sac", tmp_path / "whole", 180, checkpoint_every=50)
    with monkeypatch.context() as patch:
        fail_on_second_commit(patch, target)
        with pytest.raises(Crash):
            tiny_run("sac", tmp_path / "part", 180, checkpoint_every=50)
    part = tmp_path / "part"
    expected = 100 if target == "refresh" else 50  # the pointer was replaced: the new checkpoint is committed
    assert committed_step(part) == expected
    tiny_run("sac", part, 180, checkpoint_every=50, resume=True)
    assert curve(part) == curve(whole)
    assert_same_weights(weights(part), weights(whole))
    assert torch.load(part / "model.pt", weights_only=True)["step"] == 180
    assert [p.name for p in (part / "checkpoints").iterdir()] == [(part / "CHECKPOINT").read_text()]


def test_model_is_refreshed_from_the_committed_checkpoint(tmp_path, monkeypatch):
    with monkeypatch.context() as patch:
        fail_on_second_commit(patch, "refresh")
        with pytest.raises(Crash):
            tiny_run("sac", tmp_path / "r", 180, checkpoint_every=50)
    run = tmp_path / "r"
    assert torch.load(run / "model.pt", weights_only=True)["step"] == 50  # stale until the folder is opened
    assert torch.load(run_folder.model_path(run), weights_only=True)["step"] == 100
    RunFolder.open(run, resume=True, overwrite=False).close()
    assert torch.load(run / "model.pt", weights_only=True)["step"] == 100


def test_a_second_process_is_refused(tmp_path):
    run = tiny_run("sac", tmp_path / "r", 60)
    with RunFolder.open(run, resume=True, overwrite=False):
        with pytest.raises(RunFolderBusy, match=str(os.getpid())):
            tiny_run("sac", run, 120, resume=True)
    tiny_run("sac", run, 120, resume=True)  # the lock is gone with its holder
    assert [int(r["step"]) for r in curve(run)] == [60, 120]
    files = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != "lock"}
    with RunFolder.open(run, resume=True, overwrite=False):  # another process trains in it: --overwrite deletes nothing
        with pytest.raises(RunFolderBusy):
            tiny_run("sac", run, 60, overwrite=True)
    assert {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file() and p.name != "lock"} == files


def test_resume_refuses_other_settings(tmp_path):
    run = tiny_run("sac", tmp_path / "r", 60)
    with pytest.raises(ValueError, match="eval_every"):
        tiny_run("sac", run, 120, resume=True, eval_every=30)
    with pytest.raises(ValueError, match="seed"):
        train("sac", Reach1D, steps=120, seed=8, run_dir=run, config={"hidden_sizes": (32, 16), "batch_size": 16,
              "learning_starts": 40}, eval_every=60, eval_steps=16, progress=False, resume=True)


def test_evaluate_names_an_agent_of_another_algorithm(tmp_path):
    run = tiny_run("ddqn", tmp_path / "r", 60)
    with pytest.raises(ValueError, match="action space"):
        evaluate(run / "model.pt", Reach1D, episodes=1)  # a discrete agent on continuous actions


def test_agents_are_saved_for_checkpoint_selection(tmp_path):
    run = tiny_run("sac", tmp_path / "r", 180, agent_every=60)
    assert [step for step, _ in run_folder.saved_agents(run)] == [60, 120, 180]
    assert_same_weights(load(run_folder.saved_agents(run)[-1][1]).nets.state_dict(), weights(run))


def test_cli_resume_continues_the_run_as_it_was_started(tmp_path, capsys):
    from drlurban.__main__ import main

    run = str(tmp_path / "r")
    first = ["train", "--algo", "sac", "--scenario", "empty", "--observation", "kinematic", "--steps", "120",
             "--eval-every", "60", "--eval-steps", "20", "--set", "learning_starts=40", "--set", "batch_size=16",
             "--seed", "3", "--no-progress", "--run-dir", run, "--threads", "1"]
    main(first)
    main(["train", "--algo", "sac", "--resume", "--run-dir", run, "--no-progress", "--threads", "1"])  # its own seed and budget
    assert [int(r["step"]) for r in curve(Path(run))] == [60, 120]
    assert json.loads((Path(run) / "config.json").read_text())["seed"] == 3
    main(["train", "--algo", "sac", "--steps", "180", "--resume", "--run-dir", run, "--no-progress", "--threads", "1"])
    assert [int(r["step"]) for r in curve(Path(run))] == [60, 120, 180]
    with pytest.raises(SystemExit) as stop:
        main(["train", "--algo", "sac", "--steps", "240", "--resume", "--run-dir", run, "--scenario", "dense",
              "--no-progress"])
    assert stop.value.code == 2
    assert "env_kwargs.scenario: 'empty' in the run, 'dense' now" in capsys.readouterr().err


def other_vae_weights(path: Path) -> Path:
    """The shipped VAE with its encoder's mean layer nudged: same shape, another encoder."""
    from drlurban.vae.model import DEFAULT_WEIGHTS

    state = torch.load(DEFAULT_WEIGHTS, map_location="cpu", weights_only=True)
    state["encoder.mu.bias"] = state["encoder.mu.bias"] + 0.5
    torch.save(state, path)
    return path


def latent_run(tmp_path: Path, vae: Path, steps: int, resume: bool = False) -> Path:
    return train("sac", "drlurban/Roundabout-v0", steps=steps, seed=0, run_dir=tmp_path / "latent", resume=resume,
                 env_kwargs={"scenario": "empty", "observation": "latent", "action_type": "continuous",
                             "config": {"observation_config": {"vae": str(vae)}}},
                 config={"learning_starts": 10, "batch_size": 8, "hidden_sizes": [16]},
                 eval_every=20, eval_steps=5, progress=False)


def test_a_latent_run_records_its_encoder_and_refuses_another_one(tmp_path):
    """An agent reads only the latent of the encoder it learned with: the run records the
    weights' SHA-256, and its agent is refused an env (evaluation, demo) or a resume whose
    encoder has other weights at the same path."""
    import json
    import shutil

    from drlurban.experiments.demo import run_episode
    from drlurban.vae.model import DEFAULT_WEIGHTS, weights_digest

    vae = tmp_path / "vae.pt"
    shutil.copyfile(DEFAULT_WEIGHTS, vae)
    run = latent_run(tmp_path, vae, 20)
    recorded = json.loads((run / "config.json").read_text())["encoder_sha256"]
    assert recorded == weights_digest(DEFAULT_WEIGHTS) == weights_digest(vae)
    assert evaluate(run, episodes=1)["episodes"] == 1  # the same weights: fine

    other_vae_weights(vae)  # the file the run names now holds another encoder
    assert weights_digest(vae) != recorded
    with pytest.raises(ValueError, match=rf"learned from the latent of the VAE weights with SHA-256 {recorded[:12]}"):
        evaluate(run, episodes=1)
    with pytest.raises(ValueError, match="observation_config.vae"):
        run_episode("empty", 0, run, max_decisions=2)
    with pytest.raises(ValueError, match=r"resumed\).*SHA-256"):
        latent_run(tmp_path, vae, 40, resume=True)
    assert json.loads((run / "config.json").read_text())["encoder_sha256"] == recorded  # the record is kept


def recorded_run(tmp_path: Path, env_kwargs: dict, digest: str | None = None) -> Path:
    """A run folder whose config.json records `env_kwargs` (and `digest`, if given)."""
    run = tmp_path / "run"
    run.mkdir()
    settings = {"env": "drlurban/Roundabout-v0", "env_kwargs": env_kwargs}
    if digest is not None:
        settings["encoder_sha256"] = digest
    (run / "config.json").write_text(json.dumps(settings))
    return run


LATENT = {"scenario": "dense", "observation": "latent", "action_type": "continuous"}


def test_a_run_that_named_no_vae_is_given_its_own_encoder_whatever_the_default_is_now(tmp_path, monkeypatch):
    """A replay (evaluate, demo, the notebooks' `recorded_env`) gives a run's agent the latent
    it learned from: a run that recorded neither its VAE nor the VAE's digest (every shipped
    run of data/results) learned on data/vae/vae.pt; one that recorded only the digest, on the
    shipped VAE with that digest; a named VAE stays named. Changing the default VAE changes
    none of them."""
    import drlurban.vae.latent as latent
    from drlurban.agents import recorded_env
    from drlurban.agents.envs import encoder_digest, recorded_env_kwargs
    from drlurban.vae.model import CPU_BUDGET_WEIGHTS, PAPER_BUDGET_WEIGHTS, resolve_weights, weights_digest

    monkeypatch.setattr(latent, "DEFAULT_WEIGHTS", resolve_weights(PAPER_BUDGET_WEIGHTS))  # a later default
    unrecorded = recorded_run(tmp_path, LATENT)
    assert encoder_digest(recorded_env(unrecorded)) == weights_digest(CPU_BUDGET_WEIGHTS)
    assert encoder_digest(gym_make_default()) == weights_digest(PAPER_BUDGET_WEIGHTS)  # what the run would have been fed

    paper = weights_digest(PAPER_BUDGET_WEIGHTS)
    monkeypatch.setattr(latent, "DEFAULT_WEIGHTS", CPU_BUDGET_WEIGHTS)
    by_digest = recorded_env_kwargs({"env_kwargs": LATENT, "encoder_sha256": paper})
    assert by_digest["config"]["observation_config"]["vae"] == PAPER_BUDGET_WEIGHTS

    named = {**LATENT, "config": {"frame_skip": 4, "observation_config": {"vae": "data/vae-velocity-paper/vae.pt", "precision": "float64"}}}
    assert recorded_env_kwargs({"env_kwargs": named}) == named
    assert recorded_env_kwargs({"env_kwargs": {**LATENT, "observation": "front"}}) == {**LATENT, "observation": "front"}
    with pytest.raises(ValueError, match="SHA-256 0123456789ab.*none of the shipped VAEs"):
        recorded_env_kwargs({"env_kwargs": LATENT, "encoder_sha256": "0123456789ab" * 5})


def gym_make_default():
    import gymnasium as gym

    return gym.make("drlurban/Roundabout-v0", **LATENT)


def test_recorded_env_takes_overrides_on_top_and_refuses_another_encoder(tmp_path):
    """`recorded_env(run, scenario=..., config=...)`: the recorded env with the overrides on top
    (a config merged into the recorded one, so the recorded VAE and motion inputs stay); an
    env whose encoder is not the one the run recorded is refused."""
    from drlurban.agents import recorded_env
    from drlurban.agents.envs import encoder_digest
    from drlurban.vae.model import CPU_BUDGET_WEIGHTS, PAPER_BUDGET_WEIGHTS, weights_digest

    paper = {**LATENT, "config": {"observation_config": {"vae": PAPER_BUDGET_WEIGHTS, "motion": ["speed"]}}}
    run = recorded_run(tmp_path, paper, weights_digest(PAPER_BUDGET_WEIGHTS))
    env = recorded_env(run / "model.pt", scenario="empty", config={"frame_skip": 2})
    assert env.unwrapped.config["scenario"] == "empty" and env.unwrapped.config["frame_skip"] == 2
    assert encoder_digest(env) == weights_digest(PAPER_BUDGET_WEIGHTS) and env.observation_space.shape == (65,)
    with pytest.raises(ValueError, match="observation_config.vae"):
        recorded_env(run, config={"observation_config": {"vae": str(CPU_BUDGET_WEIGHTS)}})


def test_evaluate_and_the_demo_drive_a_shipped_run_on_its_own_encoder_after_the_default_changed(monkeypatch):
    """The shipped runs name no VAE: with the default moved to the paper-budget VAE, `evaluate`
    and the demo still feed their agents the latent of data/vae/vae.pt."""
    import drlurban.agents.evaluation as evaluation
    import drlurban.agents.envs as envs
    import drlurban.vae.latent as latent
    from drlurban.experiments.demo import run_episode
    from drlurban.vae.model import CPU_BUDGET_WEIGHTS, PAPER_BUDGET_WEIGHTS, resolve_weights, weights_digest

    monkeypatch.setattr(latent, "DEFAULT_WEIGHTS", resolve_weights(PAPER_BUDGET_WEIGHTS))
    seen = []
    check = envs.check_encoder

    def spy(recorded, env, where):
        seen.append(envs.encoder_digest(env))
        check(recorded, env, where)

    monkeypatch.setattr(evaluation, "check_encoder", spy)
    monkeypatch.setattr(envs, "check_encoder", spy)  # the demo imports it from here when it runs
    run = Path(__file__).resolve().parents[1] / "data" / "results" / "sac-empty-s0"
    evaluate(run, episodes=1)
    run_episode("empty", 0, run, max_decisions=2)
    assert seen == [weights_digest(CPU_BUDGET_WEIGHTS)] * 2
