"""The ``usn-drake`` command."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from usn_drake.app.kernel_cache import note_kernel_compile
from usn_drake.arg_types import (increasing_positive_floats, non_negative_int, positive_float, positive_int,
                                 positive_int_list, seed_value, torsion_radius)
from usn_drake.errors import (CheckpointError, GraspFileError, HardwareFault, PerceptionError, RequestError,
                              UsnDrakeError)
from usn_drake.fileio import check_output_file, check_output_folder
from usn_drake.grasping.candidates import APPROACH_POINTS, DEFAULT_APPROACH_POINTS, DEFAULT_CANDIDATES, candidate_budget


class UserError(UsnDrakeError):
    """A mistake in the command line or an input file: reported without a traceback."""


# Exit statuses of ``usn-drake run`` (and every command): a shell loop can count outcomes.
EXIT_OK = 0               # success; also a hardware run that executed, and --until perception/planning
EXIT_ERROR = 1            # the system refused (disk full, read-only, ...)
EXIT_USER_ERROR = 2       # a bad command line or input file, named in the message
EXIT_TRIAL_FAILED = 3     # the trial ran and failed: no executable plan, or the object was not held
EXIT_HARDWARE_FAULT = 4   # --hardware: the robot stopped answering or reported joints that are not finite
EXIT_STATUSES = (f"exit status: {EXIT_OK} success (a --hardware run: executed; --until: stopped as asked), "
                 f"{EXIT_TRIAL_FAILED} the trial ran and failed (result.json says why), "
                 f"{EXIT_USER_ERROR} a bad command line or input file, {EXIT_ERROR} the system refused, "
                 f"{EXIT_HARDWARE_FAULT} the robot faulted (--hardware: silent, or not finite), 130 interrupted")


def friction_coefficient(text: str) -> float:
    """argparse type: a friction coefficient, a finite number >= 0 (NaN, inf and negatives refused:
    NaN would silently score every grasp 0, inf makes the friction cones meaningless)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def _no_first_message(exc: Exception) -> str | None:
    """The first line of Drake's error when an LCM subscriber got no first message in time, else None."""
    text = str(exc)
    return text.strip().splitlines()[0] if "Timed out without receiving any message" in text else None


def _cmd_run(args: argparse.Namespace) -> int:
    from usn_drake.app.trial_run import run_scenario
    from usn_drake.station.scenario import load_scenario
    from usn_drake.systems.perception import ImageSizeMismatch

    if args.first_message_timeout is not None and not args.hardware:
        raise UserError("--first-message-timeout: only with --hardware (a simulation waits for no message)")
    scenario_path = Path(args.scenario)
    scenario = load_scenario(scenario_path, *args.overlays)
    # runs/default, runs/default+across, ...: a run with overlays does not replace the plain one
    out_dir = Path(args.out) if args.out else Path("runs") / "+".join(Path(f).stem for f in [scenario_path, *args.overlays])
    check_output_folder(out_dir, "run", inputs=[scenario_path, *args.overlays, *(
        f for f in (scenario.object.mesh_file, scenario.completion.checkpoint) if f)])
    if args.until != "perception":
        from usn_drake.app.complete_files import check_request

        c = scenario.completion
        try:
            count, name = candidate_budget(scenario.grasping.candidates, scenario.grasping.approach_points,
                                           "grasping.candidates")
            check_request(c.samples if c.method == "usn" else 1, scenario.random_seed, count,
                          names=("completion.samples", "random_seed", name))
        except RequestError as exc:
            raise UserError(f"{args.overlays[-1] if args.overlays else scenario_path}: {exc}") from None
    fixed_grasps = None
    if args.grasps:
        if args.until == "perception" or args.hardware:
            raise UserError("--grasps: only for a simulated run that plans (not with --until perception or "
                            "--hardware)")
        from usn_drake.app.grasp_files import read_grasps

        try:
            fixed_grasps = tuple(read_grasps(Path(args.grasps)))
        except GraspFileError as exc:
            raise UserError(f"--grasps {exc}") from None
    completer = None
    if args.until != "perception" and scenario.completion.method != "oracle":
        from usn_drake.app.trial import load_completer

        try:    # before any work, and named as the scenario's key
            completer = load_completer(scenario)
        except CheckpointError as exc:
            if not scenario.completion.checkpoint:    # the shipped network's file is at fault, not a key
                raise UserError(f"the shipped {scenario.completion.method} checkpoint: {exc} (reinstall, or set "
                                "completion.checkpoint)") from None
            files = " + ".join(str(f) for f in [scenario_path, *args.overlays])
            raise UserError(f"{files}: completion.checkpoint ({scenario.completion.method}): {exc}") from None
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    html = Path(args.html) if args.html else None
    progress = None if args.quiet else (lambda message: print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True))
    if args.until != "perception":
        note_kernel_compile()
    try:
        result = run_scenario(scenario, scenario_path, out_dir, until=args.until, html=html, meshcat=meshcat,
                              progress=progress, hardware=args.hardware, overlays=tuple(map(Path, args.overlays)),
                              completer=completer, first_message_timeout=args.first_message_timeout,
                              fixed_grasps=fixed_grasps)
    except PerceptionError as exc:     # the scene's files put the object where the camera misses it
        files = " + ".join(str(f) for f in [scenario_path, *args.overlays])
        raise UserError(f"{files}: {exc}") from None
    except RuntimeError as exc:
        if isinstance(exc, ImageSizeMismatch):
            raise UserError(f"--hardware: {exc}") from None
        if args.hardware and _no_first_message(exc):
            raise UserError(f"--hardware: {_no_first_message(exc)}; is the robot's LCM driver running and "
                            "publishing on that bus (the scenario's lcm_buses and each driver's lcm_bus)?") from None
        raise
    s = result.summary
    print(f"object {s['object']['name']}: {s['perception']['point_count']} points from "
          f"{s['perception']['camera']}; wrote {out_dir}/summary.json, "
          f"{', '.join(str(out_dir / f) if k != 'html' else f for k, f in s['files'].items())}")
    if result.result is not None:
        print("\n".join(trial_report_lines(result.result)))
    else:
        print(f"STOPPED after the picture (--until perception): no completion, grasp or motion, so no "
              f"result.json; the cloud is in {out_dir / s['files']['npz']}")
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in s["timings"].items()))
    if meshcat is not None and sys.stdin.isatty():
        print(f"Meshcat still serving at {meshcat.web_url()}; press Ctrl+C to quit.")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    failed = result.result is not None and result.result["status"] == "failure"
    return EXIT_TRIAL_FAILED if failed else EXIT_OK


HELD_SCORE = 0.5   # planning.grasp_rollout.HELD_SCORE (not imported: the command line starts light)


def trial_report_lines(r: dict) -> list[str]:
    """What `run` prints about a trial's ``result.json``: the ranking, the grasp chosen and why
    better ones were not, a warning when even that one has no force closure, the verdict."""
    if r["status"] == "executed":
        verdict = "EXECUTED on hardware: judge whether the object stayed in the hand"
    elif r["status"] == "planned":
        verdict = "PLANNED (not executed: --until planning)"
    elif r["success"]:
        verdict = "SUCCESS: the object stayed in the hand"
    else:
        verdict = f"FAILURE: {r['reason']}" + (f" (during {r['stage']})" if r["stage"] else "")
    if r["plan_failure"]:
        verdict += f"; {r['plan_failure']}"
    if r["reason"] == "plan_late":    # hardware: no plan in time, so nothing ranked or chosen to tell
        return [verdict]
    chosen = r["chosen_grasp"]
    why = ", ".join(f"{k} {v}" for k, v in r["rejected"]["by_reason"].items())
    if r.get("grasps_given"):
        lines = [f"{r['method']} ({r['samples']} sample(s)): {r['grasps_given']} grasp(s) given (--grasps), "
                 "tried in order; none ranked"]
    else:
        lines = [f"{r['method']} ({r['samples']} sample(s)): {r['grasps_ranked']} of {r['candidates']} candidates "
                 f"reached the mean shape and were ranked; the table check drops "
                 f"{r['table_check_rejections_in_whole_ranking']} of them"]
    if chosen:
        verb = "chose (not executed)" if r["status"] == "planned" else "executed"
        lines.append(f"{verb} #{chosen['rank']} (ranks count from 0; mean epsilon {chosen['mean_epsilon']:.4f})"
                     + (f"; the {r['rejected']['count']} ranked above it were rejected: {why}" if why else ""))
        rollout = chosen.get("rollout")
        if rollout:
            lines.append(f"tried in Drake first on {len(rollout)} shape(s): rollout score {chosen['mean_rollout']:.2f}"
                         + ("" if min(rollout) > HELD_SCORE else " (none tried held; the best-scoring one)"))
        if not chosen["mean_epsilon"] > 0 and not (rollout and min(rollout) > HELD_SCORE):
            lines.append("warning: no grasp the robot can execute is in force closure on the estimated shape "
                         "(mean epsilon 0); this one is the best left and is likely to fail")
    else:
        lines.append(f"none executed: {why}")
    return lines + [verdict]


def _cmd_loopback_robot(args: argparse.Namespace) -> int:
    from usn_drake.station.loopback_robot import LoopbackFaults, LoopbackRobot, rendered_images, write_report
    from usn_drake.station.scenario import load_scenario

    try:
        faults = LoopbackFaults(drop_status=args.drop_status, status_delay=args.status_delay,
                                silent_after=args.silent_after, nan_after=args.nan_after)
    except ValueError as exc:
        raise UserError(f"loopback-robot: --{exc.args[0].replace('_', '-', 1)}") from None

    if args.bus and args.bus.startswith("memq:"):
        raise UserError(f"--bus {args.bus}: a memq:// bus lives inside one process and cannot reach the "
                        "interface in another; give a udpm:// URL")
    scenario_path = Path(args.scenario)
    scenario = load_scenario(scenario_path, *args.overlays)
    if args.report:
        check_output_file(args.report, ".json", "--report", inputs=[scenario_path, *args.overlays])
    say = (lambda message: None) if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    say("rendering the cameras' images from the simulated station ...")
    robot = LoopbackRobot(scenario, rendered_images(scenario, scenario_path), lcm_url=args.bus, faults=faults)
    # stdout's one line tells a parent process (``bench hardware``) that the robot is on the bus
    robot.run(args.duration or float("inf"), ready=lambda: print("ready", flush=True))
    report = robot.report()
    if args.report:
        write_report(Path(args.report), report)
    arm = report["arm"]
    say(f"arm commands: {arm['commands']}, longest gap {arm['max_gap_s']} s, over {arm['expiry_s']} s: "
        f"{arm['gaps_over_expiry']}; hand commands: {report['hand_commands']}")
    return 0


def _cmd_objects(args: argparse.Namespace) -> int:
    from usn_drake.data.ycb import ycb_names

    for name in ycb_names():
        print(name)
    return 0


def _cmd_data_make(args: argparse.Namespace) -> int:
    from usn_drake.data.dataset import SPLITS, DatasetSpec, build_dataset

    from usn_drake.data.user_meshes import find_mesh_files

    if args.augment_fraction is not None and not (args.augment and 0.0 <= args.augment_fraction <= 1.0):
        raise UserError(f"--augment-fraction: must be in [0, 1] and needs --augment, got {args.augment_fraction}"
                        + ("" if args.augment else " without --augment"))
    spec = DatasetSpec(procedural_per_family=args.procedural, procedural_holdout_per_family=args.procedural_holdout,
                       use_ycb=not args.no_ycb, views_train=args.views, views_holdout_view=args.views_holdout_view,
                       views_holdout_model=args.views_holdout_model, noise=not args.no_noise, seed=args.seed,
                       shard_size=args.shard_size, augment=args.augment,
                       augment_fraction=1.0 if args.augment_fraction is None else args.augment_fraction,
                       meshes_train=find_mesh_files(args.meshes, "--meshes") if args.meshes else (),
                       meshes_holdout=(find_mesh_files(args.meshes_holdout, "--meshes-holdout")
                                       if args.meshes_holdout else ()),
                       views_meshes=args.views_meshes or 0, views_ycb=args.views_ycb or 0)
    if args.views_meshes and not args.meshes:
        raise UserError("--views-meshes: needs --meshes (the objects it gives more views)")
    if args.views_ycb and args.no_ycb:
        raise UserError("--views-ycb: not with --no-ycb (there are no YCB objects to give more views)")
    splits = args.splits.split(",") if args.splits else list(SPLITS)
    for s in splits:
        if s not in SPLITS:
            raise UserError(f"--splits: unknown split {s!r} (splits: {', '.join(SPLITS)})")
    if "train" in splits and not spec.models("train"):
        raise UserError("no training objects: --procedural 0 with --no-ycb needs --meshes")
    check_output_folder(args.out, "data make")    # resumable in place: new, empty or a dataset
    t = time.perf_counter()
    manifest = build_dataset(Path(args.out), spec, splits=splits, workers=args.workers)
    total = sum(v["examples"] for v in manifest["splits"].values())
    print(f"{args.out}: {total} examples (" + ", ".join(
        f"{k} {v['examples']}" for k, v in manifest["splits"].items()) + f") in {time.perf_counter() - t:.1f} s")
    return 0


def _cmd_data_show(args: argparse.Namespace) -> int:
    from usn_drake.data.dataset import load_split
    from usn_drake.app.plots import save_grid_pair_figure

    default = Path("runs", "data_show", f"{Path(args.data).resolve().name}-{args.split}-{args.index}.png")
    out = check_output_file(args.out or default, ".png")
    data = load_split(Path(args.data), args.split)
    if not 0 <= args.index < len(data):
        raise UserError(f"--index {args.index}: split {args.split!r} has {len(data)} examples")
    from usn_drake.fileio import write_figure

    write_figure(out, lambda tmp: save_grid_pair_figure(
        tmp, data.unpack("inputs", args.index), data.unpack("targets", args.index),
        f"{args.split} #{args.index}: {data.object_names[args.index]}"))
    print(f"wrote {out}")
    return 0


def _note_ignored_samples(args: argparse.Namespace) -> None:
    """sn and va are deterministic: a --samples given with them is ignored, and said so."""
    if args.samples is not None and args.method != "usn":
        print(f"usn-drake: note: --method {args.method} is deterministic (one shape); --samples is ignored",
              file=sys.stderr)


def _note_assumed_camera_frame(cloud: str, frame: str) -> None:
    """A .npz or .ply without a camera pose is read as camera-frame points (as a .npy always is);
    world-frame points read that way give a wrong completion without any error, so say so."""
    if frame == "camera" and Path(cloud).suffix.lower() in (".npz", ".ply"):
        print(f"usn-drake: note: {cloud} has no camera pose (no X_WC array, no usn_drake header comments): "
              "its points are taken as camera-frame (z along the view); save X_WC with world-frame points",
              file=sys.stderr)


def _cmd_complete(args: argparse.Namespace) -> int:
    from usn_drake.app.complete_files import complete_file

    out = Path(args.out or f"runs/complete_{Path(args.cloud).stem}")
    _note_ignored_samples(args)
    s = complete_file(Path(args.cloud), out, samples=args.samples or 20, method=args.method, seed=args.seed,
                      checkpoint=Path(args.checkpoint) if args.checkpoint else None,
                      sample_meshes=not args.no_sample_meshes, plot=not args.no_plot)
    _note_assumed_camera_frame(args.cloud, s["frame"])
    t = s["timings"]
    written = [f"{len(f)} sample meshes" if isinstance(f, list) else f for f in s["files"].values()]
    print(f"{args.cloud}: {s['points']} points -> {s['samples']} {args.method} sample(s); wrote {out}/ "
          f"({', '.join(written + ['summary.json'])})")
    print(f"completion + meshes {t['completion_and_meshes']:.3f} s (forward {t['forward']:.3f}, "
          f"meshing {t['meshing']:.3f}); total {t['total']:.2f} s")
    return 0


def _cmd_grasp(args: argparse.Namespace) -> int:
    from usn_drake.app.grasp_files import anneal_chains, plan_from_cloud

    out = Path(args.out)
    _note_ignored_samples(args)
    if args.planner == "anneal" and args.approach_points == "both":
        raise UserError("--approach-points both offers both grids to the uniform planner; --planner anneal needs "
                        "one placement (ellipsoid or radial)")
    if args.keep_all and args.top is not None:
        raise UserError(f"--top {args.top} and --keep-all: give one (--keep-all keeps every grasp that reaches the "
                        "mean shape)")
    if args.planner == "anneal":
        print(f"usn-drake: note: --planner anneal runs {anneal_chains(args.candidates)} chains, one candidate each "
              f"(--candidates {args.candidates} / 20, at least 4)", file=sys.stderr)
    note_kernel_compile()
    doc = plan_from_cloud(Path(args.cloud), out, samples=args.samples or 20, candidates=args.candidates,
                          metric=args.metric, method=args.method, planner=args.planner, seed=args.seed, mu=args.mu,
                          approach_points=args.approach_points,
                          checkpoint=Path(args.checkpoint) if args.checkpoint else None,
                          top=None if args.keep_all else (args.top or 20), plot=not args.no_plot)
    _note_assumed_camera_frame(args.cloud, doc["frame"])
    t = doc["timings"]
    if args.planner == "uniform" and doc["candidates"] != candidate_budget(args.candidates, args.approach_points,
                                                                           "")[0]:
        print(f"usn-drake: note: --candidates {args.candidates} made {doc['candidates']} candidates (the nearest "
              "whole grid of approach directions, rolls and spreads)", file=sys.stderr)
    print(f"kept the best {len(doc['grasps'])} of {doc['reached']} grasps reaching the mean shape "
          f"({doc['candidates']} candidates, {doc['samples']} samples); wrote {out}"
          + (f" and {out.with_name(doc['figure'])}" if doc["figure"] else ""))
    for g in doc["grasps"][:5]:
        print(f"  #{g['rank']}: mean epsilon {g['mean_epsilon']:.4f}, mean volume {g['mean_volume']:.4f}, "
              f"spread {g['spread']:.2f}, {len(g['contacts'])} contacts")
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in t.items()) +
          f"; {doc['pairs_per_s']:,.0f} grasp-shape pairs ranked per second ({doc['pairs_closed']} closed, "
          + ("all scored)" if doc['pairs_scored'] == doc['pairs_closed'] else
             f"epsilon computed for the {doc['pairs_scored']} that could be kept)"))
    return 0


def _cmd_quality(args: argparse.Namespace) -> int:
    from usn_drake.app.grasp_files import score_on_mesh

    doc = score_on_mesh(Path(args.mesh), Path(args.grasps), mu=args.mu, out=Path(args.out) if args.out else None,
                        torsion_radius=args.torsion_radius)
    for r in doc["results"][: args.show]:
        planned = r["planned_mean_epsilon"]
        soft = f", soft-finger epsilon {r['soft_finger_epsilon']:.4f}" if "soft_finger_epsilon" in r else ""
        print(f"  #{r['rank']}: epsilon {r['epsilon']:.4f} (planned mean {planned if planned is None else round(planned, 4)}),"
              f" volume {r['volume']:.4f}{soft}{'' if r['reached'] else ', never reached the mesh'}")
    rows = doc["results"]
    touched = sum(r["reached"] for r in rows)
    print(f"{len(rows)} grasps scored on {args.mesh}: {sum(r['epsilon'] > 0 for r in rows)} with epsilon > 0, "
          f"{touched} touched the mesh" + ("" if touched else
                                           " (is it the object they were planned for, in the same frame?)"))
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from usn_drake.completion.training import TrainConfig, train

    network = {}
    if args.lr <= 0:
        raise UserError(f"--lr must be > 0, got {args.lr}")
    if args.width is not None and args.width <= 0:
        raise UserError(f"--width must be > 0, got {args.width}")
    if args.width is not None:
        if args.model != "usn":
            raise UserError("--width applies to --model usn")
        network["width"] = args.width
    if args.va_hidden:
        if args.model != "va":
            raise UserError("--va-hidden applies to --model va")
        network["hidden"] = args.va_hidden
    if args.va_filters:
        if args.model != "va":
            raise UserError("--va-filters applies to --model va")
        network["filters"] = args.va_filters
    if args.dropout is not None:
        if args.model != "usn" or not 0 <= args.dropout < 1:
            raise UserError(f"--dropout applies to --model usn and must be in [0, 1), got {args.dropout}")
        network["dropout"] = args.dropout
    if not 0 < args.lr_final_fraction <= 1:
        raise UserError(f"--lr-final-fraction must be in (0, 1], got {args.lr_final_fraction}")
    if not 0 <= args.input_dropout < 1:
        raise UserError(f"--input-dropout must be in [0, 1), got {args.input_dropout}")
    out = args.out or f"runs/train_{args.model}"
    _check_train(args, out, network or None)
    config = TrainConfig(data=args.data, out=out, model=args.model, network=network or None, epochs=args.epochs,
                         batch_size=args.batch_size, lr=args.lr, seed=args.seed, val_examples=args.val_examples,
                         max_steps_per_epoch=args.max_steps, threads=args.threads, device=args.device,
                         init=args.init, input_dropout=args.input_dropout, lr_schedule=args.lr_schedule,
                         lr_final_fraction=args.lr_final_fraction)
    made = [p for p in (Path(out), *Path(out).parents) if not p.exists()]    # what train() will create
    try:
        result = train(config)
    except BaseException:
        for folder in made:    # deepest first: a run that fails before writing anything leaves no empty folder
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        raise
    print(f"{out}: {result['epochs']} epochs, best holdout-model Jaccard {result['best_holdout_model_jaccard']:.3f}"
          f" ({result['parameters']:,} parameters, {result['device']}); log in {out}/log.csv")
    if args.export:
        from usn_drake.completion.checkpoints import load_checkpoint, save_checkpoint

        model, meta = load_checkpoint(Path(out) / "best.pt")
        meta = {**meta, "data": str(args.data), "train_config": str(config)}
        save_checkpoint(args.export, model, meta=meta, half=True)
        print(f"exported half-precision weights to {args.export}")
    return 0


def _check_train(args: argparse.Namespace, out: str, network: dict | None) -> None:
    """Everything `train` can refuse, before it loads data or builds a network."""
    from usn_drake.completion.checkpoints import check_device, check_resume, read_checkpoint
    from usn_drake.data.dataset import read_manifest

    if not math.isfinite(args.lr):
        raise UserError(f"--lr must be a finite number > 0, got {args.lr}")
    read_manifest(Path(args.data))
    check_device(args.device)
    init = getattr(args, "init", None)
    if init:    # --init brings its own architecture: another one given here could not take its weights
        record = read_checkpoint(init)
        if record.get("kind") != args.model:
            raise CheckpointError(f"--init {init}: holds a {record.get('kind')!r} network, not --model {args.model}")
        fixed = record.get("config")
        if not isinstance(fixed, dict) or not fixed:
            raise CheckpointError(f"--init {init}: holds no network config (not written by `usn-drake train`?)")
        for key, option in (("width", "--width"), ("filters", "--va-filters"), ("hidden", "--va-hidden")):
            given, kept = (network or {}).get(key), fixed.get(key)
            if given is not None and kept is not None and given != (tuple(kept) if isinstance(kept, list) else kept):
                raise UserError(f"{option} {given}: conflicts with --init {init}, whose network has {key} {kept} "
                                f"(--init takes its network config from the checkpoint: leave {option} out)")
    check_output_folder(out, "train", inputs=[args.data, *([init] if init else [])])
    check_resume(out, args.model, network)
    if args.export:
        check_output_file(args.export, ".pt", "--export", inputs=[args.data, *([init] if init else [])])


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from usn_drake.completion.sampler import DEFAULT_CHECKPOINTS
    from usn_drake.app.completion_eval import evaluate_completion, table_markdown
    from usn_drake.data.dataset import read_manifest
    from usn_drake.fileio import write_json

    va = None if args.no_va else Path(args.va or DEFAULT_CHECKPOINTS["va"])
    usn = Path(args.usn or DEFAULT_CHECKPOINTS["usn"])
    if args.out:
        check_output_file(args.out, ".json", inputs=[args.data, usn, *([va] if va else [])])
    read_manifest(Path(args.data))
    if args.test_dropout is not None and not 0 <= args.test_dropout < 1:
        raise UserError(f"--test-dropout must be in [0, 1), got {args.test_dropout}")
    result = evaluate_completion(Path(args.data), Path(args.usn or DEFAULT_CHECKPOINTS["usn"]), va,
                                 samples=args.samples, limit=args.limit or None,
                                 compare_usn=Path(args.compare) if args.compare else None,
                                 meshes=not args.no_meshes, test_dropout=args.test_dropout,
                                 grid_limit=args.limit or None if args.grid_limit is None else args.grid_limit or None)
    print(table_markdown(result))
    if args.out:
        write_json(args.out, result)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from usn_drake.app import bench

    if args.out:
        check_output_file(args.out, ".json", inputs=[args.scenario])
    if args.what in ("station", "trial", "hardware", None):
        from usn_drake.station.scenario import load_scenario

        load_scenario(Path(args.scenario))    # a bad scenario fails here, naming its file and key
    if args.what in (None, "grasping", "trial", "fidelity", "hardware"):
        note_kernel_compile()
    if args.what is None:   # every benchmark, one JSON
        result = bench.bench_all(Path(args.scenario), repeats=args.repeats, sweep=not args.no_sweep,
                                 fidelity_objects=tuple(o for o in (args.objects or "").split(",") if o) or None,
                                 fidelity_poses=args.poses, workers=args.workers or 1,
                                 progress=None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True)))
    elif args.what == "station":
        result = bench.bench_station(Path(args.scenario), repeats=args.repeats)
    elif args.what == "data":
        result = bench.bench_data()
    elif args.what == "meshing":
        result = bench.bench_meshing(repeats=args.repeats)
    elif args.what == "completion":
        result = bench.bench_completion(repeats=args.repeats)
    elif args.what == "grasping":
        result = bench.bench_grasping(repeats=args.repeats)
    elif args.what == "fidelity":
        from usn_drake.app.fidelity import DEFAULT_OBJECTS, DEFAULT_POSES, bench_fidelity

        from usn_drake.data import catalog

        defaults = DEFAULT_OBJECTS
        if args.against == "trials":
            from usn_drake.app.rollout_grading import DEFAULT_GRADED_OBJECTS as defaults
        objects = tuple(o for o in (args.objects or ",".join(defaults)).split(",") if o)
        for name in objects:
            try:
                catalog.load_object(name)
            except (KeyError, ValueError) as exc:
                raise UserError(f"--objects: {exc}") from None
        if args.object_modulus is not None:
            from usn_drake.app.fidelity import check_object_modulus

            try:
                check_object_modulus(args.object_modulus)
            except ValueError as exc:
                raise UserError(f"--object-modulus: {exc}") from None
        from usn_drake.app.fidelity import HOLD_LOADS, check_hold_loads

        try:   # the option's type checks each load; the set as a whole is checked here, before any work
            hold_loads = check_hold_loads(args.hold_loads or HOLD_LOADS)
        except ValueError as exc:
            raise UserError(f"--hold-loads: {exc}") from None
        progress = None if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
        if args.against == "trials":
            from usn_drake.app.rollout_grading import DEFAULT_GRADED_GRASPS, bench_against_trials

            result = bench_against_trials(objects, grasps=args.poses or DEFAULT_GRADED_GRASPS,
                                          workers=args.workers or 1, progress=progress,
                                          rows_file=Path(args.out).with_suffix(".rows.jsonl") if args.out else None)
        else:
            result = bench_fidelity(objects, poses=args.poses or DEFAULT_POSES, workers=args.workers or 1,
                                    progress=progress, object_motion=args.object_motion,
                                    object_modulus=args.object_modulus, hold_loads=hold_loads)
    elif args.what == "hardware":
        try:
            result = bench.bench_hardware_trials(Path(args.scenario), trials=args.trials,
                                                 progress=None if args.quiet else
                                                 (lambda message: print(message, file=sys.stderr, flush=True)))
        except RuntimeError as exc:
            if not _no_first_message(exc):
                raise
            raise UserError(f"bench hardware: {_no_first_message(exc)}; the loopback robot publishes over UDP "
                            "multicast (LCM udpm, ttl=0): does this machine allow it?") from None
    elif args.what == "trial":
        result = bench.bench_trial(Path(args.scenario), sweep=not args.no_sweep,
                                   out_dir=Path(args.keep) if args.keep else None)
    else:  # argparse restricts the choices
        raise UserError(f"unknown benchmark {args.what!r}")
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        from usn_drake.fileio import write_atomically

        write_atomically(args.out, text + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="usn-drake", description=(
        "Grasping unknown objects under shape uncertainty on Drake: depth view -> MC-dropout shape "
        "completion -> robust Barrett grasp -> Panda execution."))
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario's grasp trial headlessly (see, complete, rank, reach, close, "
                                     "lift, return, rotate) and write its results", epilog=EXIT_STATUSES)
    run.add_argument("scenario", help="scenario YAML, e.g. scenarios/default.yaml")
    run.add_argument("overlays", nargs="*", default=[],
                     help="overlay YAMLs applied in order (each overrides what it names)")
    run.add_argument("--until", choices=["perception", "planning"],
                     help="stop after this stage (perception: the picture; planning: completion, grasp "
                          "ranking and the motion plan, without executing it)")
    run.add_argument("--out", help="output folder (default: runs/<scenario name>, +<overlay name> for each "
                     "overlay, e.g. runs/default+across)")
    run.add_argument("--html", help="save a self-contained Meshcat recording to this .html file")
    run.add_argument("--meshcat", action="store_true", help="serve Meshcat live and print its URL")
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.add_argument("--hardware", action="store_true",
                     help="drive the real robot: the same trial diagram over the LCM hardware interface "
                          "(lcm_buses and each driver's lcm_bus), in real time; the operator judges the outcome")
    run.add_argument("--first-message-timeout", type=positive_float, metavar="S",
                     help="--hardware: seconds (wall clock) each LCM subscriber waits for its first message "
                          "at the start before stopping with the channel named (default 10)")
    run.add_argument("--grasps", metavar="FILE",
                     help="execute the first executable grasp of this grasps.json (world frame, as run writes "
                          "it) instead of ranking any: a saved plan replayed, or a hand-written grasp tried")
    run.set_defaults(func=_cmd_run)

    loop = sub.add_parser("loopback-robot", help="a stand-in robot on the LCM bus for rehearsing `run --hardware`: "
                          "an ideal arm and hand that follow their commands, cameras showing the simulated scene")
    loop.add_argument("scenario", help="the scenario `run --hardware` will use (its drivers, cameras and buses)")
    loop.add_argument("overlays", nargs="*", default=[], help="overlay YAMLs, as for run")
    loop.add_argument("--bus", metavar="URL", help="one LCM URL for everything, instead of the scenario's lcm_buses")
    loop.add_argument("--duration", type=positive_float, metavar="S",
                      help="stop after S seconds (default: at Ctrl+C or SIGTERM)")
    loop.add_argument("--report", help="write the arm commands' arrival gaps (wall clock) as JSON here at the end")
    loop.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    faults = loop.add_argument_group("faults", "rehearse a robot that misbehaves (times from its first arm command)")
    faults.add_argument("--drop-status", type=float, default=0.0, metavar="F",
                        help="never send this fraction of status messages, at random (e.g. 0.05)")
    faults.add_argument("--status-delay", type=float, default=0.0, metavar="S",
                        help="send each status message S seconds late (e.g. 0.03)")
    faults.add_argument("--silent-after", type=float, metavar="S", help="send no status at all after S seconds")
    faults.add_argument("--nan-after", type=float, metavar="S", help="report the joints as NaN after S seconds")
    loop.set_defaults(func=_cmd_loopback_robot)

    objects = sub.add_parser("objects", help="list the YCB objects a scenario can name")
    objects.set_defaults(func=_cmd_objects)

    data = sub.add_parser("data", help="shape-completion datasets").add_subparsers(dest="data_command", required=True)
    make = data.add_parser("make", help="render partial views and voxel grids into compressed shards (resumable)")
    make.add_argument("--out", required=True, help="dataset folder (rerun the same command to resume)")
    make.add_argument("--procedural", type=non_negative_int, default=40,
                      help="training models per procedural family (default: %(default)s)")
    make.add_argument("--procedural-holdout", type=non_negative_int, default=4, help="holdout models per procedural family")
    make.add_argument("--no-ycb", action="store_true", help="no YCB objects")
    make.add_argument("--meshes", metavar="PATHS",
                      help="your own objects to train on: comma-separated mesh files or folders of them "
                           "(.obj, .stl, .ply, .off, .glb; metres, closed), in the train and holdout_view splits")
    make.add_argument("--views-meshes", type=positive_int, default=None, metavar="N",
                      help="training views per --meshes object (default: --views); more weighs your objects up "
                           "against the procedural and YCB ones")
    make.add_argument("--views-ycb", type=positive_int, default=None, metavar="N",
                      help="training views per YCB training object (default: --views); more weighs the 66 real "
                           "scanned objects up against the procedural ones")
    make.add_argument("--meshes-holdout", metavar="PATHS",
                      help="your own objects never trained on, in the holdout_model split (same form as --meshes)")
    make.add_argument("--views", type=positive_int, default=16,
                      help="views per training model, train split (default: %(default)s)")
    make.add_argument("--views-holdout-view", type=non_negative_int, default=2, help="new views per training model")
    make.add_argument("--views-holdout-model", type=non_negative_int, default=8, help="views per holdout model")
    make.add_argument("--no-noise", action="store_true", help="perfect depth (no sensor noise model)")
    make.add_argument("--augment", action="store_true",
                      help="randomise training views: noise, dropout, occlusion, viewpoint, scale (ViewAugmentation)")
    make.add_argument("--augment-fraction", type=float, default=None, metavar="F",
                      help="with --augment: randomise only this share of the training views (0-1; default 1), "
                           "the rest as the station's camera sees them")
    make.add_argument("--splits", help="comma-separated subset of train,holdout_view,holdout_model")
    make.add_argument("--seed", type=seed_value, default=0,
                      help="seeds every example's views and augmentation (default 0)")
    make.add_argument("--shard-size", type=positive_int, default=256, help="examples per shard file (default 256)")
    make.add_argument("--workers", type=positive_int, default=None, help="processes (default: all cores)")
    make.set_defaults(func=_cmd_data_make)
    show = data.add_parser("show", help="save a PNG of one example: partial input and ground truth")
    show.add_argument("--data", required=True, help="dataset folder (`usn-drake data make --out`)")
    show.add_argument("--split", default="train",
                      help="train, holdout_view or holdout_model (default: %(default)s)")
    show.add_argument("--index", type=non_negative_int, default=0,
                      help="example number in the split, from 0 (default: %(default)s)")
    show.add_argument("--out", help="PNG path (default: runs/data_show/<dataset folder name>-<split>-<index>.png)")
    show.set_defaults(func=_cmd_data_show)

    co = sub.add_parser("complete", help="complete one partial cloud: sampled shapes, mean, uncertainty, meshes")
    co.add_argument("--cloud", required=True, help=".npy (camera frame), .npz (points + X_WC) or .ply")
    co.add_argument("--samples", type=positive_int,
                    help="MC-dropout samples for --method usn; sn and va draw one shape (default: 20)")
    co.add_argument("--method", choices=["usn", "sn", "va"], default="usn",
                    help="usn: MC-dropout samples; sn: dropout off; va: Varley et al. (default: %(default)s)")
    co.add_argument("--seed", type=seed_value, default=0, help="seeds the MC-dropout samples (default: %(default)s)")
    co.add_argument("--checkpoint", help="network file (default: the shipped models/completion/<usn|va>.pt)")
    co.add_argument("--out", help="output folder (default: runs/complete_<cloud name>)")
    co.add_argument("--no-sample-meshes", action="store_true", help="mesh only the mean shape")
    co.add_argument("--no-plot", action="store_true", help="skip uncertainty.png")
    co.set_defaults(func=_cmd_complete)

    gr = sub.add_parser("grasp", help="complete a cloud and plan robust Barrett grasps over the sampled shapes")
    gr.add_argument("--cloud", required=True, help=".npy (camera frame), .npz (points + X_WC) or .ply")
    gr.add_argument("--samples", type=positive_int,
                    help="MC-dropout samples for --method usn; sn and va draw one shape (default: 20)")
    gr.add_argument("--candidates", type=positive_int, default=DEFAULT_CANDIDATES,
                    help="palm poses to try (default: %(default)s); --planner anneal runs --candidates / 20 "
                         "chains (at least 4) and keeps one candidate per chain")
    gr.add_argument("--metric", choices=["epsilon", "volume"], default="epsilon",
                    help="what the mean over the samples ranks by (default: %(default)s)")
    gr.add_argument("--method", choices=["usn", "sn", "va"], default="usn",
                    help="usn: MC-dropout samples; sn: dropout off; va: Varley et al. (default: %(default)s)")
    gr.add_argument("--approach-points", choices=list(APPROACH_POINTS), default=DEFAULT_APPROACH_POINTS,
                    help="where each candidate direction's approach starts on the ellipsoid around the shape: the "
                         "authors' centre + 1.5 x half box x direction (ellipsoid; tilts approaches towards horizontal on "
                         "flat objects), along the direction (radial), or both grids, twice the candidates (both; uniform planner "
                         "only) (default: %(default)s)")
    gr.add_argument("--planner", choices=["uniform", "anneal"], default="uniform",
                    help="uniform: a grid of --candidates poses; anneal: --candidates / 20 annealing chains, "
                         "one candidate each (default: %(default)s)")
    gr.add_argument("--mu", type=friction_coefficient, default=1.0,
                    help="friction coefficient, finite and >= 0 (GraspIt's rubber: 1.0)")
    gr.add_argument("--seed", type=seed_value, default=0,
                    help="seeds the MC-dropout samples and the annealing (default: %(default)s)")
    gr.add_argument("--top", type=positive_int,
                    help="keep the best N grasps, with their wrench-space volumes (default 20; not with --keep-all)")
    gr.add_argument("--keep-all", action="store_true",
                    help="keep every grasp that reaches the mean shape (a whole-hull volume per pair: slower)")
    gr.add_argument("--no-plot", action="store_true", help="skip the figure written beside --out (.png)")
    gr.add_argument("--checkpoint", help="network file (default: the shipped models/completion/<usn|va>.pt)")
    gr.add_argument("--out", default="grasps.json",
                    help="grasps file, .json (default: ./%(default)s); the figure goes beside it as .png")
    gr.set_defaults(func=_cmd_grasp)

    qu = sub.add_parser("quality", help="score given grasps on a mesh (e.g. the ground truth) with the same closure")
    qu.add_argument("--mesh", required=True,
                    help="the shape to score on, in the grasps' frame: e.g. a run's true_mesh.obj (world frame)")
    qu.add_argument("--grasps", required=True, help="grasps.json written by `usn-drake grasp` or `usn-drake run`")
    qu.add_argument("--mu", type=friction_coefficient, default=1.0, help="friction coefficient, finite and >= 0")
    qu.add_argument("--torsion-radius", type=torsion_radius, default=0.0, metavar="M",
                    help="also score each grasp with soft-finger contacts that resist a twist of up to "
                         "mu * M times their normal force (metres; 0: point contacts only)")
    qu.add_argument("--out", help="write the scores as JSON")
    qu.add_argument("--show", type=positive_int, default=10,
                    help="grasps to print, in the planned order of the file (default: %(default)s)")
    qu.set_defaults(func=_cmd_quality)

    tr = sub.add_parser("train", help="train a completion network (resumes when --out holds a run)")
    tr.add_argument("--data", required=True, help="dataset folder from `usn-drake data make`")
    tr.add_argument("--model", choices=["usn", "va"], default="usn",
                    help="usn: the paper's 3D CNN with dropout (SN is the same network, dropout off); va: Varley "
                         "et al.'s (default: usn)")
    tr.add_argument("--out", help="run folder (default: runs/train_<model>)")
    tr.add_argument("--epochs", type=positive_int, default=5, help="passes over the training split (default 5)")
    tr.add_argument("--batch-size", type=positive_int, default=32, help="examples per step (default 32)")
    tr.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (default 1e-3)")
    tr.add_argument("--lr-schedule", choices=["constant", "cosine"], default="constant",
                    help="cosine: decay from --lr to --lr * --lr-final-fraction over all --epochs (resumable)")
    tr.add_argument("--lr-final-fraction", type=float, default=0.05, help="the cosine schedule's last lr over --lr")
    tr.add_argument("--seed", type=seed_value, default=0, help="seeds the weights and the batch order (default 0)")
    tr.add_argument("--width", type=float, help="USN width multiplier (1.0 = the paper's 35.5 M parameters)")
    tr.add_argument("--va-filters", type=positive_int, help="VA convolution filters")
    tr.add_argument("--va-hidden", type=positive_int_list, metavar="N,N",
                    help="VA dense widths, comma-separated whole numbers >= 1 (default: 1000,128)")
    tr.add_argument("--val-examples", type=positive_int, default=256, help="examples per validation split per epoch")
    tr.add_argument("--max-steps", type=positive_int, help="cap on steps per epoch (quick runs)")
    tr.add_argument("--threads", type=positive_int, help="torch CPU threads")
    tr.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    tr.add_argument("--export", help="after training, write best.pt in half precision to this file")
    tr.add_argument("--init", help="fine-tune: start from this checkpoint's weights and network config "
                                   "(so not with another --width, --va-filters or --va-hidden; --dropout may change)")
    tr.add_argument("--dropout", type=float, help="USN training dropout rate (default: the config's, 0.2)")
    tr.add_argument("--input-dropout", type=float, default=0.0,
                    help="drop up to this fraction of occupied input voxels per example and step (augmentation)")
    tr.set_defaults(func=_cmd_train)

    ev = sub.add_parser("evaluate", help="completion Jaccard table (VA, SN, USN) on a dataset's three splits")
    ev.add_argument("--data", required=True, help="dataset folder (`usn-drake data make --out`)")
    ev.add_argument("--usn", help="USN checkpoint (default: shipped)")
    ev.add_argument("--va", help="VA checkpoint (default: shipped)")
    ev.add_argument("--no-va", action="store_true", help="leave VA out of the table")
    ev.add_argument("--samples", type=positive_int, default=10, help="MC-dropout samples for USN's mean")
    ev.add_argument("--limit", type=non_negative_int, default=512, help="examples per split (0: all)")
    ev.add_argument("--compare", help="a second USN checkpoint, scored on the same examples (e.g. the old one)")
    ev.add_argument("--no-meshes", action="store_true", help="skip mesh Jaccard and the visible-hull baseline")
    ev.add_argument("--grid-limit", type=non_negative_int,
                    help="examples of the train and holdout-view grid table (default: --limit; 0: all)")
    ev.add_argument("--test-dropout", type=float, help="USN dropout rate at test time (default: the checkpoint's)")
    ev.add_argument("--out", help="write the result as JSON")
    ev.set_defaults(func=_cmd_evaluate)

    bench = sub.add_parser("bench", help="benchmarks, printed as JSON with the machine noted")
    bench.add_argument("what", nargs="?", choices=["station", "data", "meshing", "completion", "grasping", "trial",
                                                   "fidelity", "hardware"],
                       help="which benchmark (none: all of them, one JSON); hardware: `run --hardware` against "
                            "the loopback robot in another process, the arm commands' wall-clock gaps")
    bench.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "default.yaml"),
                       help="station, trial, hardware: the scenario benchmarked (default: scenarios/default.yaml)")
    bench.add_argument("--repeats", type=positive_int, default=5,
                       help="station, meshing, completion: timed repeats, the best reported; grasping: runs of "
                       "Algorithm 1 end to end, the median reported (default 5)")
    bench.add_argument("--out", help="also write the JSON here")
    bench.add_argument("--trials", type=positive_int, default=1,
                       help="hardware: whole trials against the loopback robot, each on a bus of its own (default 1)")
    bench.add_argument("--no-sweep", action="store_true",
                       help="trial: only the default trial (not the 5 yaws x 2 viewpoints x usn/oracle sweep)")
    bench.add_argument("--keep", help="trial: keep every run's files under this folder")
    bench.add_argument("--objects", help="fidelity: comma-separated object names (default: five YCB objects)")
    bench.add_argument("--poses", type=positive_int, help="fidelity: palm poses per object (default 20)")
    bench.add_argument("--workers", type=positive_int, help="fidelity: processes, one object each (default 1)")
    bench.add_argument("--quiet", action="store_true", help="fidelity, hardware: no progress lines on stderr")
    bench.add_argument("--against", choices=("hold", "trials"), default="hold",
                       help="fidelity: judge the planner's grasps by Drake's hold test on the hand alone (default), "
                            "or grade the oracle plan's offered grasps (--poses of them per object, default 20; "
                            "default objects: ten holdout YCB objects) by whole trials, with the AUROC of the "
                            "rollout score and of epsilon")
    bench.add_argument("--object-motion", choices=("free", "still"), default="free",
                       help="fidelity: the object is free while the fingers close (default) or held still, "
                            "as the planner assumes, and freed for the hold test")
    bench.add_argument("--object-modulus", type=positive_float, metavar="PA",
                       help="fidelity: the objects' hydroelastic modulus in Pa, 1e4-1e10 (default: the "
                            "object models' default, as in scenarios' object.hydroelastic_modulus)")
    bench.add_argument("--hold-loads", type=increasing_positive_floats, metavar="G,G,...",
                       help="fidelity: the hold test's loads in multiples of the object's weight, increasing; "
                            "each grasp goes on to the next while it holds, and the JSON's hold_ladder says how "
                            "well epsilon predicts the load held (default: 1, the issue's gravity test)")
    bench.set_defaults(func=_cmd_bench)

    from usn_drake.experiments.command import add_experiment_parser

    add_experiment_parser(sub)
    return parser


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is somewhere in ``exc``'s chain of causes and contexts."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except HardwareFault as exc:
        print(f"usn-drake: the robot faulted: {exc}", file=sys.stderr)
        return EXIT_HARDWARE_FAULT
    except UsnDrakeError as exc:
        print(f"usn-drake: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("usn-drake: interrupted", file=sys.stderr)
        return 130
    except SystemError as exc:   # Ctrl+C inside a compiled (numba) kernel arrives wrapped in a SystemError
        if not _caused_by_interrupt(exc):
            raise
        print("usn-drake: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `usn-drake objects | head`: the reader has gone, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:   # the disk or the file system refused (full, read-only, gone): no traceback
        if os.environ.get("USN_DRAKE_TRACEBACK"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"usn-drake: error: {where}{exc.strerror or exc} ({type(exc).__name__}; USN_DRAKE_TRACEBACK=1 "
              "shows where)", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
