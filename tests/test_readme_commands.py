"""The README's command lines work: each is run, on tiny data, in the order the README gives.

Scope: every command line of every ```sh block of README.md (a backslash continuation joined,
a trailing `# comment` dropped). They run with bash (so `{0..9}` and `paper-seed*` expand) in
a sandbox directory that holds, as `make demo` and `make reference` would leave them,
`datasets/paper-seed0`, `paper-seed1`, `static-seed0`, `static-seed1` (the `tiny` preset at
96 x 72, 3 episodes x 240 lattice postures: CELLS; the static ones with `world.static=true`), and the
committed `sweeps/` specs replaced by the tiny lattice sweep. Each line is first rewritten by
`rewrites`, every rule with its reason: what changes is the scale (preset, seeds, episodes),
never an option's name or a command's shape, so a renamed option or a removed command in the
README fails here. A line is run, or started in the background (BACKGROUND: the cluster's
scheduler and worker, up before any line runs), or listed in NOT_RUN with why; a README line
that is none of these fails the test, and so does a NOT_RUN or BACKGROUND entry the README no
longer has.

Running the lines is long (every README ablation scores all 47 attribute subsets with every
classifier), so that test has its own marker, `readme`, and target, `make test-readme`, outside
`make test` and `make test-slow`; the check that every line is accounted for is fast.
"""
from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import pytest

from bodyx.lifecycle import die_with_parent
from conftest import ROOT, generate_dataset

pytestmark = pytest.mark.integration

README = ROOT / "README.md"
BIN = Path(sys.executable).parent
TINY_SPEC = ROOT / "tests" / "data" / "tiny-lattice-sweep.toml"

NOT_RUN = {
    "make demo": "the job these commands follow: the sandbox holds what it leaves",
    "make test": "what CI runs (.ci/run); running it from inside the suite would recurse",
}


def rewrites(port: int) -> list[tuple[str, str, str]]:
    """(pattern, replacement, why), applied in order to every README line before it runs."""
    return [
        (r"--preset paper\b", "--preset tiny --frames-per-episode 360",
         "the same scene code at 96 x 72; 360 frames an episode give the default 12 x 12 grid cells of 5 visits"),
        (r"--episodes 20\b", "--episodes 2", "a tiny dataset has 3 episodes"),
        (r'"num_disparities": 64', '"num_disparities": 16', "a 96 px wide image holds a 16 px disparity range, not 64"),
        (r"\{0\.\.9\}", "{0..1}", "two seeds stand for ten"),
        (r"\{0,1,2\}", "{0,1}", "two seeds stand for three"),
        (r"sweeps/[\w-]+\.toml|\bSPEC\.toml", "sweeps/tiny.toml", "the tiny lattice sweep stands for a committed spec"),
        (r"reports/sweeps/NAME", "reports/sweeps/cluster", "a placeholder"),
        (r"/shared/bodyx-store", "datasets/store", "the cluster's shared store, here local"),
        (r"/tmp/x\b", "out/x", "keep the sandbox the only place written"),
        (r"10\.0\.0\.5", "127.0.0.1", "servers in tests bind to 127.0.0.1 only"),
        (r"\b8786\b", str(port), "a free port"),
        (r"^rerun (\S+\.rrd)$", r"rerun rrd verify \1", "no viewer can open in a test: rerun's own check reads the file"),
    ]


BACKGROUND = ("dask scheduler", "DASK_DISTRIBUTED__WORKER__DAEMON=False dask worker")


def readme_lines(text: str) -> list[str]:
    """Every command line of every ```sh block, continuations joined, comments dropped."""
    lines = []
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        for line in re.sub(r"\\\n\s*", " ", block).splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line:
                lines.append(" ".join(line.split()))
    return lines


def rewrite(line: str, port: int) -> str:
    for pattern, replacement, _ in rewrites(port):
        line = re.sub(pattern, replacement, line)
    return line


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, proc: subprocess.Popen, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the scheduler exited with {proc.returncode} before listening")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port} after {timeout_s} s")


CELLS = ("--set", "frames_per_episode=240", "--set", "robot.postures=lattice")
"""Enough visits for the evaluator's default 12 x 12 posture grid (720 frames, every cell
visited about 5 times): the README's evaluation lines give no --quantizer."""


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory) -> Path:
    """A directory laid out like the repository after `make demo` and `make reference`."""
    root = tmp_path_factory.mktemp("readme")
    for name, seed, extra in (("paper-seed0", 0, []), ("paper-seed1", 1, []),
                              ("static-seed0", 0, ["--set", "world.static=true"]),
                              ("static-seed1", 1, ["--set", "world.static=true"])):
        generate_dataset("--preset", "tiny", "--seed", str(seed), "--out", str(root / "datasets" / name), *CELLS, *extra)
    (root / "sweeps").mkdir()
    shutil.copy(TINY_SPEC, root / "sweeps" / "tiny.toml")
    (root / "out").mkdir()
    return root


def test_every_readme_line_is_run_or_said_why_not() -> None:
    lines = readme_lines(README.read_text(encoding="utf-8"))
    for listed in [*NOT_RUN, *BACKGROUND]:
        assert any(line.startswith(listed) for line in lines), f"{listed!r} is listed here but not in README.md"
    assert len(lines) > 10, "the README's ```sh blocks were not found"


@pytest.mark.readme
def test_the_readme_commands_run_on_tiny_data(sandbox: Path) -> None:
    port = free_port()
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    lines = [rewrite(line, port) for line in readme_lines(README.read_text(encoding="utf-8"))]
    background = [line for line in lines if line.startswith(BACKGROUND)]
    started: list[subprocess.Popen] = []
    try:
        for line in sorted(background, key=lambda line: not line.startswith("dask scheduler")):
            # `exec env`: the line's own process replaces bash (an environment prefix kept), so the
            # parent-death signal armed here reaches it: a killed test leaves no cluster behind
            started.append(subprocess.Popen(["bash", "-c", f"exec env {line}"], cwd=sandbox, env=env,
                                            start_new_session=True, preexec_fn=partial(die_with_parent, os.getpid()),
                                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
            if line.startswith("dask scheduler"):
                wait_for_port(port, started[-1])
        if background:
            _wait_for_a_worker(f"tcp://127.0.0.1:{port}")
        for line in lines:
            if line in background or any(line.startswith(n) for n in NOT_RUN):
                continue
            proc = subprocess.run(["bash", "-c", line], cwd=sandbox, env=env, capture_output=True, text=True,
                                  timeout=900)
            assert proc.returncode == 0, (f"README line failed (exit {proc.returncode}): {line}\n"
                                          f"{proc.stderr[-3000:]}")
    finally:
        for proc in started:
            os.killpg(proc.pid, 15)
            proc.wait(timeout=30)


def _wait_for_a_worker(address: str) -> None:
    from distributed import Client

    with Client(address, timeout=30) as client:
        client.wait_for_workers(1, timeout=60)
