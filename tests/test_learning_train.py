"""Both recipes for a few hundred steps on the real SearchEnv, resumption, evaluation, the CLI."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from egoseek.learning.checkpoint import load_checkpoint
from egoseek.learning.evaluate import evaluate_env, spl
from egoseek.learning.policy import LearnedPolicy, PolicyError, load_policy, policy_payload
from egoseek.learning.replay import FrameReplay
from egoseek.learning.sac_config import cpu, paper
from egoseek.learning.sac_curl import SacCurl
from egoseek.learning.train import Trainer, make_env, newest_frame, train

SMALL = dict(hidden_dim=16, latent_dim=8, conv_filters=4, train_homes=1, eval_episodes=1,
             log_every=20)  # fmt: skip


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # bit-for-bit comparisons and a fair share of the CI machine
    yield
    torch.set_num_threads(threads)


def small_paper(**overrides):
    """The paper's recipe (100x100 frames, crop 84, CURL, schedule) with narrow networks."""
    base = dict(SMALL, total_steps=200, learning_starts=150, batch_size=4,
                eval_every=200, checkpoint_every=200)  # fmt: skip
    return dataclasses.replace(paper(), **{**base, **overrides})


def small_cpu(**overrides):
    """The CPU recipe (demonstrations, behaviour cloning, SAC with demo batches), small."""
    base = dict(SMALL, total_steps=200, batch_size=8, demo_episodes=1, bc_pretrain_updates=5,
                dagger_rounds=1, dagger_episodes=1,
                eval_every=200, checkpoint_every=100)  # fmt: skip
    return dataclasses.replace(cpu(), **{**base, **overrides})


def test_paper_recipe_runs_on_the_search_env(tmp_path):
    progress = train(small_paper(max_steps=30), tmp_path, recipe="paper", progress_bar=False)
    assert progress.step == 200 and progress.episode >= 200 // 30  # max_steps truncates them
    assert (tmp_path / "checkpoint.pt").is_file() and any((tmp_path / "tb").iterdir())
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars = EventAccumulator(str(tmp_path / "tb"))
    scalars.Reload()
    logged = set(scalars.Tags()["scalars"])
    assert {"train/critic_loss", "train/actor_loss", "train/alpha", "train/curl_accuracy",
            "eval/success_rate", "episode/return"} <= logged  # fmt: skip
    policy = load_policy(tmp_path / "policy.pt")
    assert policy.image_size == 100 and policy.meta["recipe"] == "paper"
    metrics = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert metrics[-1]["step"] == 200 and metrics[-1]["episodes"] == 1


def test_replay_frames_equal_the_env_observation(tmp_path):
    cfg = small_cpu()
    env = make_env(cfg, seed=0)
    replay = FrameReplay(500, cfg.frame_size, cfg.history)
    obs, _ = env.reset(seed=3)
    replay.add_reset(newest_frame(obs, cfg), obs["mask"], obs["head"])
    rng = np.random.default_rng(0)
    for _ in range(7):
        obs, reward, terminated, _, _ = env.step(rng.uniform(-1, 1, 5))
        replay.add_step(
            np.zeros(5), reward, terminated, newest_frame(obs, cfg), obs["mask"], obs["head"]
        )
    from egoseek.learning.policy import preprocess_depth

    stacked = replay.stack(np.array([replay.written - 1]))[0]
    np.testing.assert_array_equal(stacked, preprocess_depth(obs["depth"], 84, 2))
    env.close()


def test_cpu_recipe_runs_with_demonstrations_and_resumes_as_if_never_stopped(tmp_path):
    # One run checks both the recipe's phases and resumption: demonstrations, DAgger, SAC with
    # demo batches and a memory (a small one: the planner's path hint is the costly part), an
    # evaluation after the checkpoint the interrupted run resumes from.
    cfg = small_cpu(total_steps=120, checkpoint_every=60, update_every=2, eval_every=90,
                    memory_size=16, memory_cell=0.5, max_steps=30)  # fmt: skip
    whole = Trainer(cfg, tmp_path / "whole", recipe="cpu", progress_bar=False)
    whole.run()
    assert whole.progress.demos_done and whole.demos.written > 2
    assert whole.replay.written == 120 + whole.progress.episode  # one slot per obs
    assert whole.agent.updates == 60  # update_every 2, learning_starts 0
    assert whole.replay.memory.shape[1:] == (16, 16) and whole.replay.memory.any()
    batch = whole.sample()
    assert batch.demo.sum() == 2 and batch.depth.shape == (8, 5, 42, 42)  # 25% of 8 from demos
    assert batch.memory.shape == (8, 16, 16) and batch.prev_action.shape == (8, 5)
    first = Trainer(cfg, tmp_path / "split", recipe="cpu", progress_bar=False)
    first.run(stop_at_step=60)  # "killed" after its first checkpoint
    assert first.progress.step < 120
    resumed = train(cfg, tmp_path / "split", recipe="cpu", resume=True, progress_bar=False)
    assert resumed.step == 120
    a = load_checkpoint(tmp_path / "whole" / "checkpoint.pt")
    b = load_checkpoint(tmp_path / "split" / "checkpoint.pt")
    for name in ("critic", "critic_target", "actor", "curl"):
        for key, value in a["agent"][name].items():
            assert torch.equal(value, b["agent"][name][key]), (name, key)
    for key, value in a["replay"]["arrays"].items():  # the memory maps among them
        np.testing.assert_array_equal(value, b["replay"]["arrays"][key])
    assert a["rng"] == b["rng"] and a["agent"]["updates"] == b["agent"]["updates"]


def test_resume_needs_a_checkpoint_and_the_same_recipe(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint.pt"):
        train(small_cpu(), tmp_path / "none", resume=True, progress_bar=False)
    train(small_paper(total_steps=160), tmp_path / "run", progress_bar=False)
    saved = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    del saved["config"]["max_steps"]  # a run begun before the recipe had this field
    torch.save(saved, tmp_path / "run" / "checkpoint.pt")
    resumed = train(small_paper(total_steps=160), tmp_path / "run", resume=True, progress_bar=False)
    assert resumed.step == 160  # the missing field took its default: the same recipe
    with pytest.raises(ValueError, match="another recipe"):
        train(small_cpu(), tmp_path / "run", resume=True, progress_bar=False)


def tiny_policy_file(tmp_path, cfg=None):
    cfg = cfg or small_cpu(hidden_layers=2, memory_size=0, previous_action=False)  # stateless
    payload = policy_payload(SacCurl(cfg, seed=0), recipe="cpu", steps=0, seed=0,
                             head_enabled=True, wall_s=0.0)  # fmt: skip
    path = tmp_path / "policy.pt"
    torch.save(payload, path)
    return path


@pytest.mark.parametrize("name", ["random", "frontier", "noisy", "learned"])
def test_eval_runs_each_policy(tmp_path, name):
    spec = {"learned": str(tiny_policy_file(tmp_path)),
            "noisy": f"noisy:{tiny_policy_file(tmp_path)}"}.get(name, name)  # fmt: skip
    policy = load_policy(spec, seed=0)
    env = make_env(
        small_cpu(), seed=0, randomize_height=False, camera_height=1.65, height_noise=0.0
    )
    episodes = []
    summary = evaluate_env(env, policy, 3, seed=0, progress=False, episodes_out=episodes)
    env.close()
    assert summary["episodes"] == 3 and len(episodes) == 3
    assert 0 <= summary["spl"] <= summary["success_rate"] <= 1
    assert 1 <= summary["mean_steps"] <= 100
    assert summary["mean_steps"] == np.mean([e["steps"] for e in episodes])


def test_frontier_finds_targets_random_does_not():
    env = make_env(small_cpu(), seed=0, randomize_height=False, camera_height=1.65, height_noise=0.0,
                   placement="no-cabinets", scene=[0, 1, 2])  # fmt: skip
    frontier = evaluate_env(env, load_policy("frontier"), 4, seed=1, progress=False)
    random = evaluate_env(env, load_policy("random", seed=0), 4, seed=1, progress=False)
    env.close()
    assert frontier["success_rate"] >= 0.5 > random["success_rate"]
    assert frontier["collisions_per_episode"] < random["collisions_per_episode"]


def test_spl():
    assert spl(True, 4.0, 8.0) == 0.5 and spl(True, 4.0, 3.0) == 1.0 and spl(False, 4.0, 4.0) == 0.0
    assert spl(True, float("inf"), 3.0) == 0.0


def test_learned_policy_is_deterministic_and_accepts_other_frame_sizes(tmp_path):
    policy = load_policy(tiny_policy_file(tmp_path))
    assert isinstance(policy, LearnedPolicy)
    rng = np.random.default_rng(0)
    obs = {"depth": rng.random((5, 84, 84), dtype=np.float32),
           "mask": np.zeros(29, np.float32), "head": np.zeros(2, np.float32)}  # fmt: skip
    a, b = policy.act(obs), policy.act(obs)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (5,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
    bigger = policy.act({**obs, "depth": rng.random((5, 100, 100), dtype=np.float32)})
    assert bigger.shape == (5,)
    with pytest.raises(PolicyError, match="history"):
        policy.act({**obs, "depth": obs["depth"][:3]})


def test_policy_errors_say_what_to_do(tmp_path, monkeypatch):
    import egoseek.learning.policy as policy_module

    monkeypatch.setattr(policy_module, "DEFAULT_POLICY", tmp_path / "missing.pt")
    for name in ("search", "default"):  # default: another name for the shipped policy
        with pytest.raises(PolicyError, match="egoseek train --recipe search"):
            load_policy(name)
    with pytest.raises(PolicyError, match="unknown policy"):
        load_policy("no-such-policy")
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(PolicyError, match="not a torch file"):
        load_policy(tmp_path / "junk.pt")


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True, text=True,
                          timeout=120)  # fmt: skip


def test_cli_eval_json_and_errors(tmp_path, capsys):
    done = run_cli("eval", "--policy", "random", "--episodes", "2", "--homes", "1", "--json",
                   "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert set(summary) == {
        "success_rate",
        "spl",
        "mean_steps",
        "collisions_per_episode",
        "episodes",
    }
    assert summary["episodes"] == 2
    from egoseek.cli import main  # the refusals in-process: the console script's own main()

    assert main(["eval", "--policy", str(tmp_path / "nope.pt"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "unknown policy" in err and "Traceback" not in err
    assert main(["train", "--recipe", "cpu", "--out", str(tmp_path / "r"), "--steps", "-1"]) == 2
    assert "--steps must be 0 or more" in capsys.readouterr().err


def test_dagger_rounds_label_the_students_steps_with_the_teacher(tmp_path):
    cfg = small_cpu(demo_episodes=1, dagger_rounds=1, dagger_episodes=1, dagger_beta=0.5,
                    bc_pretrain_updates=3, max_steps=30)  # fmt: skip
    trainer = Trainer(cfg, tmp_path, recipe="cpu", progress_bar=False)
    env = make_env(cfg, seed=0)
    trainer.collect_demos(env)
    env.close()
    demos, n = trainer.demos, len(trainer.demos)
    first_episode_end = int(np.argmax(demos.ep_step[1:n] == 0)) + 1  # the second reset slot
    taught = demos.has_next[:first_episode_end]
    np.testing.assert_array_equal(demos.action[:first_episode_end][taught],
                                  demos.expert[:first_episode_end][taught])  # fmt: skip
    rest = demos.has_next[first_episode_end:n]
    differs = np.any(demos.action[first_episode_end:n] != demos.expert[first_episode_end:n], axis=1)
    assert 0 < differs[rest].sum() < rest.sum()  # beta 0.5: some student steps, some teacher's


def test_table1_writes_markdown_json_and_plot(tmp_path):
    from egoseek.learning.table1 import run_table1

    report = run_table1({"random": load_policy("random", seed=0)}, tmp_path, episodes=1, homes=1,
                        progress=False)  # fmt: skip
    cells = report["rows"]["random"]
    assert len(cells) == 12  # 2 splits x 3 heights x 2 placements
    assert {"train 1.65 no-cabinets", "held-out 0.45 everywhere"} <= set(cells)
    text = (tmp_path / "table1.md").read_text()
    assert "| random | held-out | 1.05 m |" in text and "92% / 75%" in text  # the paper's column
    assert json.loads((tmp_path / "table1.json").read_text())["rows"]["random"] == cells
    assert (tmp_path / "table1.png").stat().st_size > 1000
