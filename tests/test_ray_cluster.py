"""``experiment --ray ADDRESS`` on a real two-node Ray cluster on this machine: a node killed mid-sweep loses no item.

Both nodes are ``ray start --block`` processes of their own, so the worker node can die as a
machine would: its raylet, object store, agents and workers at once (SIGKILL), while one of its
workers runs an item. The sweep is the real command a user runs (``usn-drake experiment jaccard
--ray ADDRESS``), compared with the same items run in this process. Token authentication is on,
as for a cluster on a network; every Ray process of the test, its driver included, runs outside
pytest, so nothing of Ray's state is left in this process.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

BIN = Path(sys.executable).parent   # the venv's own ray and usn-drake: every node runs this Python
E1 = ["--per-split", "3", "--splits", "holdout_model,train", "--samples", "4", "--quiet"]
UP_S = 60.0      # for both nodes to join
SWEEP_S = 120.0
ALIVE = """import json, sys, time, ray
ray.init(address=sys.argv[1], log_to_driver=False)
deadline = time.monotonic() + float(sys.argv[2])
while len([n for n in ray.nodes() if n["Alive"]]) < 2 and time.monotonic() < deadline:
    time.sleep(0.2)
print(json.dumps([{"alive": n["Alive"], "resources": n["Resources"]} for n in ray.nodes()]))
"""


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _node_processes(pgid: int) -> dict[int, str]:
    """pid -> command line (Ray's process title) of one node's live processes: the process group of
    its ``ray start`` (raylet, agents) and the raylet's workers, each of which has a group of its own."""
    procs = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, ppid, pgrp = stat.read_text().rsplit(")", 1)[1].split()[:3]
            if state != "Z":
                cmd = (stat.parent / "cmdline").read_bytes().decode(errors="replace")
                procs[int(stat.parent.name)] = int(ppid), int(pgrp), cmd.replace("\0", " ").strip()
        except (OSError, ValueError):
            pass   # gone meanwhile
    group = {pid for pid, (_, pgrp, _) in procs.items() if pgrp == pgid}
    return {pid: cmd for pid, (ppid, _, cmd) in procs.items() if group & {pid, ppid}}


class Cluster:
    """A head and a worker node, 1 CPU each, with their own temp dirs and agent ports (two nodes
    on one machine would otherwise both take the agents' default ports)."""

    def __init__(self, temp: Path):
        self.temp = temp
        self.env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32),
                    "RAY_USAGE_STATS_ENABLED": "0"}
        self.port, = _free_ports(1)
        self.address = f"{ray.util.get_node_ip_address()}:{self.port}"
        self.nodes: dict[str, subprocess.Popen] = {}

    def start(self, name: str, args: list[str]) -> None:
        temp = self.temp / name
        temp.mkdir()
        agent, grpc, env_agent, metrics, dashboard = _free_ports(5)
        cmd = [str(BIN / "ray"), "start", "--block", *args, "--num-cpus", "1",
               "--resources", json.dumps({name: 1}), "--temp-dir", str(temp), "--include-log-monitor", "false",
               "--dashboard-agent-listen-port", str(agent), "--dashboard-agent-grpc-port", str(grpc),
               "--runtime-env-agent-port", str(env_agent), "--metrics-export-port", str(metrics),
               "--dashboard-port", str(dashboard)]
        with open(temp / "ray_start.log", "w") as log:
            self.nodes[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                                                start_new_session=True)

    def kill(self, name: str) -> None:
        """SIGKILL to every process of the node at once, as when its machine dies."""
        for pid in _node_processes(self.nodes[name].pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        self.nodes[name].wait(10)

    def alive(self, wait_s: float = 0.0) -> list[dict]:
        """The nodes as ``ray.nodes()`` sees them (from a driver of its own), once both are alive or
        after ``wait_s``."""
        out = subprocess.run([sys.executable, "-c", ALIVE, self.address, str(wait_s)], env=self.env,
                             capture_output=True, text=True, timeout=wait_s + 60)
        assert out.returncode == 0, out.stderr[-3000:]
        return json.loads(out.stdout.splitlines()[-1])

    def logs(self) -> str:
        return "\n".join(f"--- {p}\n{p.read_text()[-2000:]}" for p in sorted(self.temp.glob("*/ray_start.log")))


@pytest.fixture
def cluster():
    """Torn down whatever the test did: only this test's Ray processes (``ray stop`` would end every
    Ray process on the machine), then their files."""
    temp = Path(tempfile.mkdtemp(prefix="usn-ray-"))   # short: Ray's socket paths must fit 107 bytes
    cluster = Cluster(temp)
    try:
        cluster.start("head", ["--head", "--port", str(cluster.port), "--include-dashboard", "false"])
        cluster.start("worker", ["--address", cluster.address])
        yield cluster
    finally:
        for name in cluster.nodes:
            cluster.kill(name)
        shutil.rmtree(temp, ignore_errors=True)


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]


def _alive(nodes: list[dict]) -> list[str]:
    return sorted(name for n in nodes if n["alive"] for name in ("head", "worker") if name in n["resources"])


@pytest.mark.slow
def test_a_node_killed_mid_sweep_loses_no_item(cluster, tmp_path):
    from usn_drake.cli import main

    assert main(["experiment", "jaccard", "--out", str(tmp_path / "local"), *E1]) == 0   # while the nodes start
    local = {row["key"]: row for row in _rows(tmp_path / "local")}
    nodes = cluster.alive(wait_s=UP_S)
    assert _alive(nodes) == ["head", "worker"], f"{nodes}\n{cluster.logs()}"

    log = tmp_path / "sweep.log"
    with open(log, "w") as f:
        sweep = subprocess.Popen([str(BIN / "usn-drake"), "experiment", "jaccard", "--out", str(tmp_path / "ray"),
                                  *E1, "--ray", cluster.address], env=cluster.env, stdout=f, stderr=subprocess.STDOUT)
    worker, deadline = cluster.nodes["worker"].pid, time.monotonic() + SWEEP_S
    try:
        while not any(title.startswith("ray::call_item") for title in _node_processes(worker).values()):
            assert sweep.poll() is None, "the sweep ended before the worker node ran an item:\n" + log.read_text()
            assert time.monotonic() < deadline, "no item ran on the worker node"
            time.sleep(0.05)
        cluster.kill("worker")   # with that item in flight: it has no row unless Ray runs it again on the head
        sweep.wait(SWEEP_S)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    output = log.read_text()
    assert sweep.returncode == 0, output

    lines = _rows(tmp_path / "ray")
    assert sorted(r["key"] for r in lines) == sorted(local), output   # every item once: none lost, none twice
    assert not (tmp_path / "ray" / "errors.jsonl").exists(), output
    for row in lines:   # the same values (torch's thread count may move the last digits)
        want = local[row["key"]]
        assert row.keys() == want.keys()
        for k, v in row.items():
            assert v == (pytest.approx(want[k]) if isinstance(v, float) else want[k]), (row["key"], k)
    this_run = json.loads((tmp_path / "ray" / "summary.json").read_text())["this_run"]
    assert (this_run["ran"], this_run["failed"]) == (len(local), 0)
