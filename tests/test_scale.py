"""Episodes over Ray workers (learning/workers.py, docs/scale.md): real Ray, real processes.

One two-node Ray cluster on this machine serves the module (`ray start --head --num-cpus 1`
and a second node joined with `ray start --address`, in a temp dir with free ports, killed
at the end); the serial results are computed once in this process. Episodes are the random
baseline in one home: cheap, and its actions come from its own generator, which is what a
worker must reseed to give the serial results.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")  # the `test` extra installs it

from egoseek.cli import main  # noqa: E402
from egoseek.learning.evaluate import evaluate  # noqa: E402
from egoseek.learning.policy import load_policy  # noqa: E402
from egoseek.learning.workers import WorkerError, check_ray, ray_pool  # noqa: E402

EPISODES = 4
EVAL = ["eval", "--policy", "random", "--homes", "1", "--episodes", str(EPISODES), "--json",
        "--no-progress"]  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def answers(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def ray_node(temp: Path, *args: str) -> subprocess.Popen:
    """One `ray start --block` in its own process group (so all of it can be killed), with
    every port it opens chosen free, so that it meets no other Ray on this machine."""
    ports = {flag: str(free_port()) for flag in (
        "--ray-client-server-port", "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port",
        "--metrics-export-port", "--runtime-env-agent-port", "--node-manager-port",
        "--object-manager-port")}  # fmt: skip
    cmd = ["ray", "start", "--block", "--num-cpus", "1", "--temp-dir", str(temp),
           "--disable-usage-stats", *args, *(x for kv in ports.items() for x in kv)]  # fmt: skip
    log = open(temp / f"node-{len(list(temp.glob('node-*')))}.log", "w")  # noqa: SIM115
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The address of a two-node Ray cluster (one CPU each) on 127.0.0.1."""
    temp = Path(tmp_path_factory.mktemp("ray"))
    port = free_port()
    address = f"127.0.0.1:{port}"
    nodes = [ray_node(temp, "--head", "--port", str(port), "--node-ip-address", "127.0.0.1",
                      "--include-dashboard", "false")]  # fmt: skip
    try:
        while not answers(port):  # the head's GCS is up: the second node may join it
            time.sleep(0.2)
        nodes.append(ray_node(temp, "--address", address))
        yield address
    finally:
        for node in nodes:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(node.pid, signal.SIGKILL)
            node.wait(30)


@pytest.fixture(scope="module")
def pool(cluster):
    """This process connected to the cluster once both nodes have joined."""
    with ray_pool(2, address=cluster) as pool:
        while pool.ray.cluster_resources().get("CPU", 0) < 2:
            time.sleep(0.2)
        yield pool


@pytest.fixture(scope="module")
def serial():
    """The serial run's episodes (no Ray), as ``--episodes-out`` writes them."""
    episodes: list[dict] = []
    evaluate(load_policy("random", seed=0), episodes=EPISODES, homes=1, progress=False,
             episodes_out=episodes)  # fmt: skip
    return episodes


def egoseek(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True,
                          text=True, timeout=300, **kw)  # fmt: skip


def processes() -> dict[int, tuple[int, int, str]]:
    """pid -> (parent, process group, command line) of every process here."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if stat[0] != "Z":
            out[int(d)] = (int(stat[1]), int(stat[2]), cmd)
    return out


def children(parent: int) -> set[int]:
    """Direct children: a Ray the command started would be among them; the cluster fixture's
    own Ray starts workers under its raylets at any time, deeper down."""
    return {p for p, (ppid, _, _) in processes().items() if ppid == parent}


def descendants(root: int) -> set[int]:
    procs = processes()
    found, frontier = set(), {root}
    while frontier:
        frontier = {p for p, (parent, _, _) in procs.items() if parent in frontier} - found
        found |= frontier
    return found


def wait_for_episode_worker(match) -> int:
    """The pid of a Ray worker playing an episode (its title names the task), among the
    processes that ``match(pid, pgid)``."""
    while True:
        for pid, (_, pgid, cmd) in processes().items():
            if cmd.startswith("ray::_play_in_worker") and match(pid, pgid):
                return pid
        time.sleep(0.05)


def test_one_two_three_workers_give_the_serial_episodes(pool, serial):
    """In flight at once: 1, 2 or 3 episodes (3 is more than the cluster's 2 CPUs: Ray queues
    the third), over two nodes; every episode's result is the serial one, bit for bit."""
    policy = load_policy("random", seed=0)
    for workers in (1, 2, 3):
        episodes: list[dict] = []
        evaluate(policy, episodes=EPISODES, homes=1, progress=False, episodes_out=episodes,
                 pool=dataclasses.replace(pool, workers=workers))  # fmt: skip
        assert episodes == serial, f"{workers} workers"


def test_fullbody_episodes_over_the_cluster_are_the_serial_ones(pool):
    """eval-fullbody's episodes (Algorithm 1 with fetch, noisy search, the abstract model given
    fetch's body) as Ray tasks over both nodes: the serial results, episode by episode."""
    from egoseek.motion.evaluate import parse_method
    from egoseek.motion.fullbody import FullBodyRun, run_fullbody
    from egoseek.motion.generators import make_generator

    methods = ("ours:3", "noisy", "abstract:body")
    run = FullBodyRun(characters=("fetch",), methods=methods,
                      specs={m: parse_method(m, 10) for m in methods}, seeds=range(1000, 1002),
                      scene=1000, placement="no-cabinets", max_steps=8)  # fmt: skip
    generators = {"fetch": make_generator("fetch")}
    random = load_policy("random", seed=0)
    policies = {"policy": random, "noisy": load_policy("noisy:random", seed=0)}
    serial = run_fullbody(run, generators, policies)
    assert run_fullbody(run, generators, policies, pool=pool) == serial


def test_a_search_round_and_rollout_over_the_cluster_are_the_serial_ones(pool):
    """``train --recipe search``'s episodes (goal_collect.py) over both nodes: a DAgger round's
    dataset and a PPO rollout, bit for bit the ones played in this process."""
    import numpy as np
    import torch

    from egoseek.learning.goal_collect import Collector
    from egoseek.learning.goal_policy import GoalMapPolicy, build_net
    from egoseek.learning.goal_train import SMOKE, make_search_env, policy_payload

    recipe = dataclasses.replace(SMOKE, episodes_per_round=3, rl_episodes=2)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in every worker: the same float results
    torch.manual_seed(0)
    policy = GoalMapPolicy(policy_payload(build_net(recipe.net), recipe, rounds=0, seed=0,
                                          wall_s=0.0))  # fmt: skip
    env = make_search_env(recipe, 0)
    try:
        serial, over = Collector(policy, env, recipe, 0), Collector(policy, env, recipe, 0, pool)
        (data, stats), (theirs, their_stats) = serial.dagger_round(1), over.dagger_round(1)
        assert stats == their_stats and all(np.array_equal(data[k], theirs[k]) for k in data)
        rollout, their_rollout = serial.rollout(0), over.rollout(0)
        for field in ("goal", "gaze", "logp", "value", "reward", "done"):
            assert np.array_equal(getattr(rollout, field), getattr(their_rollout, field)), field
    finally:
        env.close()
        torch.set_num_threads(threads)


def test_cli_over_the_cluster_reruns_a_killed_workers_episode_and_gives_the_serial_ones(
    cluster, serial, tmp_path
):
    """``--workers 3 --address auto`` on the two-CPU cluster (a warning: 2 will run); one of
    the cluster's workers is killed (kill -9) while it plays an episode: that episode is played
    again elsewhere, the command exits 0, says so, and every episode is the serial one."""
    out = tmp_path / "episodes.json"
    cmd = [sys.executable, "-m", "egoseek", *EVAL, "--workers", "3", "--address", "auto",
           "--episodes-out", str(out)]  # fmt: skip
    env = {**os.environ, "RAY_ADDRESS": cluster}  # what `auto` finds first, as in Ray
    cli = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           env=env)  # fmt: skip
    try:
        mine = os.getpgid(cli.pid)
        victim = wait_for_episode_worker(lambda pid, pgid: pgid != mine)  # the cluster's worker
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = cli.communicate(timeout=300)
    finally:
        cli.kill()
    assert cli.returncode == 0, stderr
    assert "--workers 3 but the cluster has 2 CPUs: 2 workers will run" in stderr
    assert "re-ran 1 episode elsewhere" in stderr
    assert json.loads(out.read_text()) == serial
    assert json.loads(stdout)["episodes"] == EPISODES, stdout


def interrupt(cmd: list[str], ready) -> tuple[subprocess.Popen, dict[int, str]]:
    """Run ``cmd``, and once ``ready(pid)`` holds send it SIGINT as a terminal would; the ended
    command and the processes it had started by then (pid -> command line)."""
    # SIGINT as in a terminal: a shell that started this run in the background (no job control)
    # would have it ignored, and the child inherits that
    cli = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    try:
        while not ready(cli.pid):
            assert cli.poll() is None, cli.communicate()
            time.sleep(0.05)
        procs = processes()
        started = {p: procs[p][2] for p in descendants(cli.pid) if p in procs}
        cli.send_signal(signal.SIGINT)
        cli.communicate(timeout=120)
    finally:
        cli.kill()
    return cli, started


def running(title: str):
    """Whether a process with this title (a Ray task's or actor's) runs under ``pid``."""
    return lambda pid: any(
        processes().get(p, (0, 0, ""))[2].startswith(title) for p in descendants(pid)
    )


def assert_ended_with_nothing_left(cli: subprocess.Popen, started: dict[int, str]) -> None:
    assert cli.returncode == 130
    left = {p: processes()[p][2][:60] for p in started if p in processes()}
    assert not left, f"Ray processes left behind: {left}"


def test_ctrl_c_ends_every_ray_process_the_command_started():
    cmd = [sys.executable, "-m", "egoseek", "eval", "--policy", "random", "--homes", "1",
           "--episodes", "200", "--workers", "2", "--no-progress"]  # fmt: skip
    cli, started = interrupt(cmd, running("ray::_play_in_worker"))
    assert any("raylet" in command for command in started.values())
    assert_ended_with_nothing_left(cli, started)


def test_ctrl_c_of_training_over_workers_ends_every_ray_process_it_started(tmp_path):
    """The paper recipe's actor-learner (``train --workers 2``), interrupted while its rollout
    actors play: the command exits 130 and leaves no Ray process behind."""
    cmd = [sys.executable, "-m", "egoseek", "train", "--recipe", "paper", "--workers", "2",
           "--out", str(tmp_path / "run"), "--no-progress"]  # fmt: skip
    assert_ended_with_nothing_left(*interrupt(cmd, running("ray::RolloutActor.play")))


def hang_up(server: socket.socket) -> None:
    """Accept every connection and close it at once, until ``server`` is closed."""
    with contextlib.suppress(OSError):
        while True:
            server.accept()[0].close()


def test_bad_worker_flags_get_one_line_and_start_nothing(capsys):
    closed = f"127.0.0.1:{free_port()}"  # nothing listens there
    other = socket.create_server(("127.0.0.1", 0))  # a service that is no Ray: it hangs up
    other_at = f"127.0.0.1:{other.getsockname()[1]}"
    threading.Thread(target=hang_up, args=(other,), daemon=True).start()
    for args, says in (
        (["--workers", "0"], "--workers must be 1 or more, got 0"),
        (["--workers", "2", "--address", closed], f"--address {closed}: no Ray cluster answers"),
        (["--workers", "2", "--address", other_at], f"{other_at} answers but is no Ray cluster"),
        (["--workers", "2", "--memory-limit", "-1"], "--memory-limit must be a positive"),
    ):
        before = children(os.getpid())
        assert main([*EVAL, *args]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and says in lines[0], lines
        assert children(os.getpid()) == before  # no Ray started
    other.close()


def test_without_ray_the_command_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets where it is missing
    assert main([*EVAL, "--workers", "2"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "egoseek eval: --workers above 1 needs Ray, which is not installed: "
        "pip install 'egoseek[ray]'"
    ]


def test_a_ray_without_what_we_use_is_refused():
    check_ray(ray)  # the installed one has everything
    old = types.SimpleNamespace(__version__="2.5.0", **{k: getattr(ray, k) for k in dir(ray)
                                                        if not k.startswith("_")})  # fmt: skip
    with pytest.raises(WorkerError, match="Ray 2.5.0 is too old"):
        check_ray(old)
    lacking = types.SimpleNamespace(__version__="2.61.0", init=ray.init, remote=ray.remote)
    with pytest.raises(WorkerError, match="it lacks ray.shutdown"):
        check_ray(lacking)


def test_one_worker_plays_in_this_process_without_importing_ray():
    code = ("import json, sys\nfrom egoseek.cli import main\n"
            f"assert main({[*EVAL, '--episodes', '1', '--workers', '1']!r}) == 0\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'ray')))")  # fmt: skip
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout.splitlines()[-1]) == []


# -- training over workers (learning/actor_learner.py) ---------------------------------------


def tiny(recipe, **overrides):
    """A recipe with narrow networks in one home, short episodes (tests/test_learning_train.py's)."""
    from egoseek.learning.sac_config import cpu, paper

    small = dict(hidden_dim=16, latent_dim=8, conv_filters=4, train_homes=1, eval_episodes=1,
                 log_every=10, max_steps=15)  # fmt: skip
    return dataclasses.replace({"cpu": cpu, "paper": paper}[recipe](), **{**small, **overrides})


def test_demonstrations_and_dagger_over_the_cluster_fill_the_serial_buffer(pool, tmp_path, request):
    """Demonstrations and a DAgger round (the student drives half the steps) played as Ray
    tasks over both nodes: the demonstration buffer is the serial run's, array for array, and
    so is the policy cloned from it."""
    import numpy as np
    import torch

    from egoseek.learning.train import Trainer, make_env

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in the workers: the student acts bit for bit the same
    request.addfinalizer(lambda: torch.set_num_threads(threads))
    cfg = tiny("cpu", demo_episodes=2, dagger_rounds=1, dagger_episodes=2, bc_pretrain_updates=3,
               batch_size=8, memory_size=16, memory_cell=0.5)  # fmt: skip
    serial = Trainer(cfg, tmp_path / "serial", recipe="cpu", progress_bar=False)
    env = make_env(cfg, seed=0)
    serial.collect_demos(env)
    env.close()
    ray_run = Trainer(cfg, tmp_path / "ray", recipe="cpu", progress_bar=False, pool=pool)
    ray_run.collect_demos(None)
    assert serial.demos.written > 4  # 4 episodes, each a reset and its steps
    a, b = serial.demos.state_dict(), ray_run.demos.state_dict()
    for key, value in a["arrays"].items():
        np.testing.assert_array_equal(value, b["arrays"][key], err_msg=key)
    taught = a["arrays"]["has_next"]
    assert (a["arrays"]["action"][taught] != a["arrays"]["expert"][taught]).any()  # student steps
    for key, value in serial.agent.actor.state_dict().items():
        assert torch.equal(value, ray_run.agent.actor.state_dict()[key]), key


def test_actor_learner_over_the_cluster_trains_logs_and_resumes(pool, tmp_path):
    """The paper's recipe (tiny) as actor-learner: two rollout actors, one per node, send
    episodes; the learner updates once per step after learning_starts, logs, evaluates, and a
    run stopped at its first checkpoint resumes from the saved step to the end."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from egoseek.learning.checkpoint import load_checkpoint
    from egoseek.learning.train import Trainer, train

    cfg = tiny("paper", total_steps=60, learning_starts=30, batch_size=4, checkpoint_every=30,
               eval_every=60, refresh_every=5)  # fmt: skip
    first = Trainer(cfg, tmp_path, recipe="paper", progress_bar=False, pool=pool)
    first.run(stop_at_step=30)
    saved = load_checkpoint(tmp_path / "checkpoint.pt")["progress"]
    assert 30 <= saved["step"] < 60 and saved["submitted"] >= saved["episode"] + 1
    resumed = train(cfg, tmp_path, recipe="paper", resume=True, progress_bar=False, pool=pool)
    assert resumed.step == 60 and resumed.submitted > saved["submitted"]
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    assert state["agent"]["updates"] == 60 - 30 + 1  # steps 30..60, as the serial loop
    assert state["replay"]["written"] == 60 + resumed.episode  # one slot per observation
    scalars = EventAccumulator(str(tmp_path / "tb"))
    scalars.Reload()
    assert {"train/critic_loss", "train/actor_loss", "eval/success_rate",
            "episode/return"} <= set(scalars.Tags()["scalars"])  # fmt: skip
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["step"] == 60


def test_a_rollout_actor_killed_mid_episode_is_replaced_and_the_run_ends(pool, tmp_path, capfd):
    """kill -9 of a rollout actor while it plays: the learner starts another actor, plays that
    episode again, says so, and trains to the end."""
    from egoseek.learning.train import Trainer

    cfg = tiny("paper", total_steps=60, learning_starts=30, batch_size=4, checkpoint_every=60,
               eval_every=60)  # fmt: skip
    trainer = Trainer(cfg, tmp_path, recipe="paper", progress_bar=False, pool=pool)
    run = threading.Thread(target=trainer.run)
    run.start()
    victim = None
    while victim is None and run.is_alive():
        victim = next((pid for pid, (_, _, cmd) in processes().items()
                       if cmd.startswith("ray::RolloutActor.play")), None)  # fmt: skip
        time.sleep(0.05)
    assert victim is not None, "the run ended before an actor was seen playing"
    os.kill(victim, signal.SIGKILL)
    run.join(300)
    assert not run.is_alive() and trainer.progress.step == 60
    err = capfd.readouterr().err
    assert "a rollout actor died; started another and re-ran 1 episode" in err, err


def test_train_bad_worker_flags_get_one_line(tmp_path, capsys):
    closed = f"127.0.0.1:{free_port()}"
    train = ["train", "--recipe", "cpu", "--out", str(tmp_path / "run"), "--no-progress"]
    for args, says in (
        (["--workers", "0"], "--workers must be 1 or more, got 0"),
        (["--workers", "2", "--address", closed], f"--address {closed}: no Ray cluster answers"),
    ):
        before = children(os.getpid())
        assert main([*train, *args]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and says in lines[0], lines
        assert children(os.getpid()) == before  # no Ray started
    assert not (tmp_path / "run").exists()


def test_training_without_workers_never_imports_ray(tmp_path):
    """The serial path (``--workers 1``): demonstrations, a DAgger round and SAC steps in this
    process, and no ``ray`` module loaded."""
    code = ("import dataclasses, json, sys\n"
            "from egoseek.learning.sac_config import cpu\n"
            "from egoseek.learning.train import train\n"
            "cfg = dataclasses.replace(cpu(), hidden_dim=16, latent_dim=8, conv_filters=4,\n"
            "    train_homes=1, eval_episodes=1, max_steps=10, demo_episodes=1, dagger_rounds=1,\n"
            "    dagger_episodes=1, bc_pretrain_updates=2, batch_size=8, memory_size=16,\n"
            "    memory_cell=0.5, total_steps=12, eval_every=12, checkpoint_every=12)\n"
            f"assert train(cfg, {str(tmp_path)!r}, progress_bar=False).step == 12\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'ray')))")  # fmt: skip
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout.splitlines()[-1]) == []


def test_bench_scale_times_the_actor_learner_in_process_and_over_actors(pool):
    """``bench scale``'s actor-learner rows (a tiny paper recipe): each mode explores, then the
    learner updates once per step to the end, and every rate is measured."""
    from egoseek.learning.bench import bench_actor_learner

    result = bench_actor_learner(pool, (2,), "cpu", explore_steps=60, update_steps=20,
                                 recipe=tiny("paper", batch_size=4))  # fmt: skip
    modes = [(row["workers"], row["ray"]) for row in result["results"]]
    assert modes == [(1, False), (2, True)]
    for row in result["results"]:
        assert row["env_steps"] == 80 and row["updates"] == 20 + 1, row  # steps 60..80
        for key in ("explore_steps_per_s", "update_steps_per_s", "updates_per_s"):
            assert row[key] is not None and row[key] > 0, (key, row)
    assert result["explore_steps_speedup_2"] > 0 and result["update_steps_speedup_2"] > 0


def test_bench_scale_on_a_device_torch_does_not_see_says_so(capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    before = children(os.getpid())
    assert main(["bench", "scale", "--device", "cuda", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--device cuda: torch sees no CUDA device here" in err[0], err
    assert children(os.getpid()) == before  # no Ray started
