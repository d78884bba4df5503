"""``bench hardware``: ``run --hardware`` against the loopback robot in a process of its own, and
the wall-clock gaps between the arm commands it received."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from usn_drake.app.machine import machine_info

READY_TIMEOUT = 120.0   # s for the loopback robot to render its images and get on the bus


def _first_line(stream, timeout: float) -> str | None:
    """The first line of a child's stdout, or None if none comes within ``timeout`` seconds."""
    import selectors

    with selectors.DefaultSelector() as selector:
        selector.register(stream, selectors.EVENT_READ)
        if not selector.select(timeout):
            return None
    return stream.readline().strip()


def bench_hardware(scenario: Path, until: str | None = None, timeout: float = 180.0, faults=None) -> dict:
    """``run --hardware`` against the stand-in robot (``station.loopback_robot``) in a process of
    its own, over a UDP multicast bus on this machine: the real-time side of a hardware run, which
    simulation cannot show. The figure is the robot's view of the arm commands: their wall-clock
    gaps against the 50 ms after which Drake's Franka driver takes a command as expired.
    ``faults``: a ``station.loopback_robot.LoopbackFaults`` for the robot to play."""
    import random
    import tempfile

    from pydrake.lcm import DrakeLcm

    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import load_scenario

    url = f"udpm://239.241.129.92:{random.randint(20000, 29999)}?ttl=0"   # this machine only, a port of its own
    loaded = load_scenario(scenario)
    with tempfile.TemporaryDirectory(prefix="usn_drake_bench_hardware_") as tmp:
        report, errors = Path(tmp) / "robot.json", Path(tmp) / "robot.err"
        with open(errors, "w") as err, subprocess.Popen(
                [sys.executable, "-m", "usn_drake.cli", "loopback-robot", str(scenario), "--bus", url,
                 "--report", str(report), "--duration", str(timeout), "--quiet", *_fault_flags(faults)],
                stdout=subprocess.PIPE, stderr=err, text=True) as robot:
            try:
                ready = _first_line(robot.stdout, READY_TIMEOUT)
                if ready != "ready":
                    raise RuntimeError("the loopback robot did not start: " + (
                        f"no word in {READY_TIMEOUT:.0f} s" if ready is None else
                        f"it exited (status {robot.wait()})" if ready == "" else f"it said {ready!r}"))
                t = time.perf_counter()
                run = run_scenario(loaded, Path(scenario), Path(tmp) / "run", until=until, hardware=True,
                                   lcm=DrakeLcm(url))
                wall = time.perf_counter() - t
                if robot.poll() is not None:   # the interface would have gone on with its last status
                    raise RuntimeError(f"the loopback robot stopped during the run (exit {robot.returncode})")
            except BaseException as exc:
                robot.kill()
                robot.wait()
                output = errors.read_text().strip()
                if output:
                    exc.add_note(f"the loopback robot's output:\n{output[-2000:]}")
                raise
            finally:
                if robot.poll() is None:
                    robot.send_signal(signal.SIGINT)
                    try:
                        robot.wait(30)
                    except subprocess.TimeoutExpired:
                        robot.kill()
                        robot.wait()
        if not report.exists():
            raise RuntimeError(f"the loopback robot wrote no report:\n{errors.read_text()[-2000:]}")
        commands = json.loads(report.read_text())
    arm = commands["arm"]
    timings = {k: round(v, 3) for k, v in run.timings.items()}
    return {"benchmark": "hardware", "scenario": str(scenario), "bus": url, "until": until or "whole trial",
            "status": run.result["status"] if run.result else "perception only", "run_wall_s": round(wall, 2),
            "perception_points": run.summary["perception"]["point_count"],
            "timings": timings, "arm_commands": arm, "hand_commands": commands["hand_commands"],
            "last_arm_position": commands["last_arm_position"], "last_hand_command": commands["last_hand_command"],
            "max_arm_step_rad": commands["max_arm_step_rad"], "status_sent": commands["status_sent"],
            "status_dropped": commands["status_dropped"], "faults": commands["faults"],
            "target": f"no gap between arm commands over {arm['expiry_s']} s",
            "meets_target": arm["gaps_over_expiry"] == 0, "machine": machine_info()}


def _fault_flags(faults) -> list[str]:
    """``loopback-robot``'s flags for ``faults`` (None: none)."""
    if faults is None:
        return []
    flags = ["--drop-status", str(faults.drop_status), "--status-delay", str(faults.status_delay)]
    for flag, value in (("--silent-after", faults.silent_after), ("--nan-after", faults.nan_after)):
        if value is not None:
            flags += [flag, str(value)]
    return flags


def bench_hardware_trials(scenario: Path, trials: int = 1, progress=None) -> dict:
    """``bench_hardware`` ``trials`` times: every trial's gaps, how many met the target, and the
    99th percentile and the longest gap over all of them."""
    runs = []
    for i in range(trials):
        runs.append(bench_hardware(scenario))
        arm = runs[-1]["arm_commands"]
        if progress:
            progress(f"hardware trial {i + 1}/{trials}: {runs[-1]['status']}, {arm['commands']} arm commands, "
                     f"{arm['gaps_over_expiry']} gaps over {arm['expiry_s']} s, longest {arm['max_gap_s']} s")
    if trials == 1:
        return runs[0]
    arms = [r["arm_commands"] for r in runs]
    return {"benchmark": "hardware", "scenario": str(scenario), "trials": trials,
            "target": runs[0]["target"],
            "trials_meeting_target": sum(r["meets_target"] for r in runs),
            "gaps_over_expiry_per_trial": [a["gaps_over_expiry"] for a in arms],
            "p99_gap_s_per_trial": [a.get("p99_gap_s") for a in arms],
            "max_gap_s_per_trial": [a["max_gap_s"] for a in arms],
            "max_gap_s": max(a["max_gap_s"] for a in arms if a["max_gap_s"] is not None),
            "statuses": [r["status"] for r in runs], "runs": runs, "machine": machine_info()}
