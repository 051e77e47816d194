"""``egoseek eval-fullbody`` end to end on a short run, and its argument errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from egoseek.cli import main
from egoseek.motion.evaluate import abstract_body, parse_method, spl_term
from egoseek.motion.generators import make_generator
from egoseek.sim.agent import AgentConfig

PFNN_DIR = Path(__file__).resolve().parents[2] / "shared" / "pfnn" / "network"


def test_eval_fullbody_writes_results_table_and_figure(tmp_path, capsys):
    """All three characters in one evaluation (pfnn where its weights are: not shipped)."""
    out = tmp_path / "results"
    characters = ("fetch", "biped", "pfnn") if PFNN_DIR.is_dir() else ("fetch", "biped")
    code = main(
        [
            "eval-fullbody", "--policy", "random", "--character", ",".join(characters),
            "--M", "3", "--baselines", "1-step:3,abstract", "--episodes", "1",
            "--max-steps", "12", "--json", "--out", str(out), "--pfnn-weights", str(PFNN_DIR),
        ]
    )  # fmt: skip
    assert code == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["character"], r["method"]) for r in rows] == [
        (c, m) for c in characters for m in ("ours:3", "1-step:3", "abstract")
    ]
    for r in rows:
        assert r["episodes"] == 1 and 0 <= r["spl"] <= r["success_rate"] <= 1
        assert r["mean_steps"] <= 12
    ours = next(r for r in rows if r["method"] == "ours:3" and r["character"] == "fetch")
    assert ours["success_rate"] == 1 or ours["attempts"] >= 12 / 3  # a plan per 3 steps
    saved = json.loads((out / "results.json").read_text())
    assert len(saved["episodes"]) == 3 * len(characters)
    assert (out / "table.md").read_text().startswith("| character | method |")
    assert (out / "figure7.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--character", "robot"], "choose from fetch, biped, pfnn"),
        (["--M", "x"], "expected whole numbers"),
        (["--baselines", "2-step"], "unknown method '2-step'"),
        (["--character", "pfnn"], "--pfnn-weights"),
        (["--policy", "nowhere.pt"], "unknown policy"),
    ],
)
def test_eval_fullbody_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    assert main(["eval-fullbody", "--episodes", "1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_methods_and_spl():
    kind, cfg = parse_method("ours:5", 10)
    assert kind == "policy" and (cfg.T, cfg.M, cfg.method) == (10, 5, "ours")
    assert parse_method("1-step:10", 10)[1].one_step_horizon == 10
    assert parse_method("noisy", 10)[0] == "noisy"
    assert parse_method("abstract", 10)[1] is None
    assert parse_method("abstract:body", 10)[1] is None
    assert parse_method("abstract:footprint+speed", 10)[1] is None
    with pytest.raises(ValueError, match="abstract:LIMITS"):
        parse_method("abstract:wings", 10)
    assert spl_term(True, 2.0, 4.0) == 0.5 and spl_term(False, 2.0, 2.0) == 0.0
    assert spl_term(True, 2.0, 1.0) == 1.0


def test_bench_motion_reports_every_generator(capsys):
    assert main(["bench", "motion", "--json", "--repeats", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert set(rows) == {"fetch", "biped"}
    for row in rows.values():
        assert row["ms_per_step"] > 0 and row["line_position_error_m"] < 0.05


def test_eval_fullbody_options_reach_the_episodes(tmp_path):
    """--sidesteps and --imagine-with-copies change what runs (so they are wired through)."""
    runs = {}
    for extra in ([], ["--sidesteps", "yes"], ["--imagine-with-copies"]):
        out = tmp_path / ("run" + "".join(extra))
        args = ["eval-fullbody", "--policy", "frontier", "--character", "fetch", "--M", "3"]
        args += ["--baselines", "", "--episodes", "1", "--seed", "1000", "--max-steps", "30"]
        assert main([*args, *extra, "--out", str(out)]) == 0
        saved = json.loads((out / "results.json").read_text())
        assert saved["args"]["sidesteps"] == ("yes" if "yes" in extra else "auto")
        runs[" ".join(extra)] = saved["episodes"][0]
    assert len({json.dumps(r, sort_keys=True) for r in runs.values()}) == 3, runs


def test_abstract_body_gives_the_abstract_model_the_characters_limits():
    base = AgentConfig()
    fetch = abstract_body(make_generator("fetch"), base)
    assert fetch.body_radius == 0.28  # fetch's round base is wider than the 0.25 m cylinder
    assert fetch.max_step[:2] == (0.15, 0.0)  # 1.0 m/s over a 0.15 s step, no side-steps
    assert fetch.max_step[2:] == base.max_step[2:]  # turns and the head as the policy's
    only = abstract_body(make_generator("fetch"), base, limits=("footprint", "speed"))
    assert only.body_radius == 0.28 and only.max_step[:2] == (0.15, base.max_step[1])
    biped = abstract_body(make_generator("biped"), base)
    assert (
        biped.max_step == base.max_step and biped.body_radius == base.body_radius
    )  # 1.6 m/s > 1.33


def test_eval_fullbody_abstract_body_runs_the_slower_body(tmp_path):
    out = tmp_path / "body"
    args = ["eval-fullbody", "--policy", "frontier", "--character", "fetch", "--M", "1"]
    args += ["--baselines", "abstract,abstract:body", "--episodes", "1", "--max-steps", "40"]
    assert main([*args, "--out", str(out)]) == 0
    episodes = {e["method"]: e for e in json.loads((out / "results.json").read_text())["episodes"]}
    assert episodes["abstract:body"]["character"] == "fetch"
    free, body = episodes["abstract"], episodes["abstract:body"]
    # the same scenario and policy; the body walks at most 0.15 m a step, the free model 0.2
    assert body["path_length"] <= 0.15 * body["steps"] + 1e-6
    assert free["path_length"] != body["path_length"]  # the body changed what was walked


def test_the_policy_plans_its_way_for_the_body_it_drives():
    """The replanner tells a memory policy (the shipped searcher: its executor's way over its map)
    the radius its plans keep (fetch's 0.28 m base, the biped's 0.25 m), and an abstract model
    with fetch's footprint does the same."""
    from egoseek.learning.policy import load_policy
    from egoseek.motion.evaluate import run_abstract_episode, run_episode
    from egoseek.sim.task import SearchEnv

    policy = load_policy("search")
    _, config = parse_method("ours:1", 3)
    for character, radius in (("fetch", 0.28), ("biped", 0.25)):
        env = SearchEnv(scene=1000, randomize_height=False, height_noise=0.0, max_steps=2)
        run_episode(env, policy, make_generator(character), config, seed=1000, max_steps=2)
        assert policy.smap.body_radius == radius
    wide = abstract_body(make_generator("fetch"), limits=("footprint",))
    env = SearchEnv(scene=1000, randomize_height=False, height_noise=0.0, agent_config=wide)
    run_abstract_episode(env, policy, seed=1000, max_steps=2)
    assert policy.smap.body_radius == 0.28
