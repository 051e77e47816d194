"""The supervisor with plain Python children: escalation, respawn, required, orphans, output."""

from __future__ import annotations

import io
import os
import re
import signal

import pytest
from test_launch_helpers import kill_quietly, python_node, run_driver, summary_of, wait_gone

from egoseek.launch.output import Printer, use_color

SLEEPER = "import time\nprint('ready')\nwhile True: time.sleep(1)"
IGNORES_SIGINT = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
def on_term(*_):
    print('got SIGTERM')
    sys.exit(3)
signal.signal(signal.SIGTERM, on_term)
print('ready')
while True: time.sleep(1)
"""
IGNORES_BOTH = """
import signal, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
print('ready')
while True: time.sleep(1)
"""
# starts a grandchild in its own process group (it gets no death signal of ours)
WITH_GRANDCHILD = """
import os, signal, subprocess, sys, time
ignore = {ignore!r}
for sig in ignore:
    signal.signal(getattr(signal, sig), signal.SIG_IGN)
code = "import signal, time\\n" + "".join(
    f"signal.signal(signal.{{s}}, signal.SIG_IGN)\\n" for s in ignore) + "time.sleep(600)"
child = subprocess.Popen([sys.executable, "-c", code])
print('pids', os.getpid(), child.pid)
while True: time.sleep(1)
"""
FAST = {"sigint": 0.5, "sigterm": 0.5, "sigkill": 1.0}


def test_child_ignoring_sigint_gets_sigterm_and_one_ignoring_sigterm_gets_sigkill():
    launcher = run_driver(
        [python_node("polite", SLEEPER), python_node("deaf", IGNORES_SIGINT),
         python_node("stubborn", IGNORES_BOTH)],
        timeouts=FAST,
    )  # fmt: skip
    try:
        launcher.wait_for(r"\]\s+ready", count=3)
        launcher.signal(signal.SIGINT)
        assert launcher.wait() == 0, launcher.text()
    finally:
        launcher.kill()
    text = launcher.text()
    assert re.search(r"\[deaf\]\s+got SIGTERM", text)
    assert summary_of(text, "polite") == "stopped by SIGINT (killed by SIGINT)"
    assert summary_of(text, "deaf") == "stopped by SIGTERM (exit 3)"
    assert summary_of(text, "stubborn") == "stopped by SIGKILL (killed by SIGKILL)"


def test_second_ctrl_c_skips_to_the_next_signal():
    launcher = run_driver([python_node("deaf", IGNORES_SIGINT)], timeouts={"sigint": 30.0})
    try:
        launcher.wait_for(r"\]\s+ready")
        launcher.signal(signal.SIGINT)
        launcher.wait_for(r"stopping: SIGINT received")
        launcher.signal(signal.SIGINT)  # without it the launcher would wait 30 s
        assert launcher.wait(timeout=15) == 0
    finally:
        launcher.kill()
    assert summary_of(launcher.text(), "deaf") == "stopped by SIGTERM (exit 3)"


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
@pytest.mark.parametrize("ignore", [(), ("SIGINT", "SIGTERM")])
def test_no_orphan_when_the_launcher_is_killed(how, ignore):
    code = WITH_GRANDCHILD.format(ignore=list(ignore))
    launcher = run_driver([python_node("a", code), python_node("b", code)], timeouts=FAST)
    pids: list[int] = []
    try:
        for match in launcher.wait_for(r"pids (\d+) (\d+)", count=2):
            pids += [int(match.group(1)), int(match.group(2))]
        launcher.signal(how)
        launcher.wait()
        left = wait_gone(pids, timeout=15)
        assert not left, f"orphans after {how.name} to the launcher: {left}\n{launcher.text()}"
    finally:
        launcher.kill()
        kill_quietly(pids)


def test_grandchildren_of_a_crashed_node_are_killed():
    code = WITH_GRANDCHILD.format(ignore=[]).replace(
        "while True: time.sleep(1)", "time.sleep(0.3)\nsys.exit(4)"
    )
    launcher = run_driver([python_node("a", code), python_node("keep", SLEEPER)], timeouts=FAST)
    pids: list[int] = []
    try:
        match = launcher.wait_for(r"pids (\d+) (\d+)")[0]
        pids = [int(match.group(1)), int(match.group(2))]
        launcher.wait_for(r"a crashed \(exit 4\)")
        assert not wait_gone(pids), launcher.text()
        launcher.signal(signal.SIGTERM)
        assert launcher.wait() == 1, "a node that crashed for good is a failed run"
    finally:
        launcher.kill()
        kill_quietly(pids)


def test_respawn_backs_off_and_gives_up_after_max_retries():
    crash = "print('run')\nraise SystemExit(5)"
    respawn = {"delay": 0.1, "max_delay": 1.0, "max_retries": 2}
    launcher = run_driver(
        [python_node("flaky", crash, respawn=respawn), python_node("keep", SLEEPER)]
    )
    try:
        launcher.wait_for(r"gave up after 2 restart")
        launcher.signal(signal.SIGINT)
        assert launcher.wait() == 1
    finally:
        launcher.kill()
    text = launcher.text()
    assert len(re.findall(r"\[flaky\]\s+run", text)) == 3, text
    assert "restarting in 0.1 s" in text and "restarting in 0.2 s" in text
    assert summary_of(text, "flaky") == "exit 5, gave up after 2 restart(s), restarted 2x"


def test_a_node_that_crash_looped_the_whole_run_makes_the_launch_fail():
    respawn = {"delay": 0.05, "max_delay": 0.2}  # no max_retries: restarted for ever
    launcher = run_driver(
        [python_node("flaky", "raise SystemExit(4)", respawn=respawn), python_node("keep", SLEEPER)]
    )
    try:
        launcher.wait_for(r"flaky crashed \(exit 4\); restarting", count=3)
        launcher.signal(signal.SIGINT)
        assert launcher.wait() == 1, launcher.text()
    finally:
        launcher.kill()
    loop = re.search(r"flaky crash-looped the whole run: (\d+) crashes in (\d+) starts \(last: exit 4\)",
                     launcher.text())  # fmt: skip
    assert loop and int(loop.group(1)) >= 3, launcher.text()


def test_a_node_that_crashed_then_ran_healthy_leaves_the_launch_ok(tmp_path):
    marker = tmp_path / "starts"
    code = (f"import pathlib, time\np = pathlib.Path({str(marker)!r})\nn = len(p.read_text()) "
            "if p.exists() else 0\np.write_text('x' * (n + 1))\nif n < 2: raise SystemExit(4)\n"
            "time.sleep(0.5)\nprint('healthy')\nwhile True: time.sleep(1)")  # fmt: skip
    respawn = {"delay": 0.05, "max_delay": 0.2}
    launcher = run_driver([python_node("flaky", code, respawn=respawn)], timeouts=FAST)
    try:
        launcher.wait_for(r"\[flaky\]\s+healthy")
        launcher.signal(signal.SIGINT)
        assert launcher.wait() == 0, launcher.text()
    finally:
        launcher.kill()
    assert "crash-looped" not in launcher.text()


def test_required_node_failure_stops_everything_with_exit_1():
    launcher = run_driver(
        [python_node("keep", SLEEPER),
         python_node("vital", "import time; time.sleep(0.5); raise SystemExit(3)", required=True)],
        timeouts=FAST,
    )  # fmt: skip
    try:
        assert launcher.wait() == 1, launcher.text()
    finally:
        launcher.kill()
    text = launcher.text()
    assert "stopping: required node vital failed" in text
    assert summary_of(text, "keep") == "stopped by SIGINT (killed by SIGINT)"


def test_required_node_exiting_cleanly_ends_the_run_with_exit_0():
    launcher = run_driver(
        [python_node("keep", SLEEPER), python_node("job", "print('done')", required=True)]
    )
    try:
        assert launcher.wait() == 0, launcher.text()
    finally:
        launcher.kill()
    assert "stopping: required node job exited" in launcher.text()


def test_duration_stops_cleanly_with_exit_0():
    launcher = run_driver([python_node("keep", SLEEPER)], duration=1.0)
    try:
        assert launcher.wait() == 0, launcher.text()
    finally:
        launcher.kill()
    assert "stopping: --duration 1 s reached" in launcher.text()


def test_a_command_that_cannot_start_is_a_failure():
    launcher = run_driver(
        [
            {"name": "ghost", "argv": ["/nonexistent/ghost"], "required": True},
            python_node("keep", SLEEPER),
        ]
    )
    try:
        assert launcher.wait() == 1
    finally:
        launcher.kill()
    assert "ghost: cannot run '/nonexistent/ghost'" in launcher.text()


def test_output_prefix_and_colour_rules(monkeypatch):
    out, err = io.StringIO(), io.StringIO()
    printer = Printer(["camera", "transformer"], out, err)
    printer.line("camera", b"hello\r")
    printer.launch("started")
    assert out.getvalue() == "[camera]      hello\n"  # not a terminal: no colour
    assert err.getvalue() == "[launch]      started\n"
    coloured = io.StringIO()
    Printer(["camera"], coloured, coloured, color=True).line("camera", b"hi")
    assert coloured.getvalue().startswith("\033[96m[camera]")

    master, slave = os.openpty()
    with os.fdopen(slave, "w") as tty:
        monkeypatch.delenv("NO_COLOR", raising=False)
        assert use_color(tty)
        monkeypatch.setenv("NO_COLOR", "1")
        assert not use_color(tty)
    os.close(master)
