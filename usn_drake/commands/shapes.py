"""`usn-drake complete`, `grasp` and `quality`: one cloud's completion, the robust grasps planned over
its sampled shapes, and given grasps scored on a mesh with the same closure."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from usn_drake.app.kernel_cache import note_kernel_compile
from usn_drake.arg_types import positive_int, seed_value, torsion_radius
from usn_drake.commands.common import UserError
from usn_drake.grasping.candidates import APPROACH_POINTS, DEFAULT_APPROACH_POINTS, DEFAULT_CANDIDATES, candidate_budget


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


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add `complete`, `grasp` and `quality`, in that order."""
    co = subparsers.add_parser("complete", help="complete one partial cloud: sampled shapes, mean, uncertainty, meshes")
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

    gr = subparsers.add_parser("grasp", help="complete a cloud and plan robust Barrett grasps over the sampled shapes")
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

    qu = subparsers.add_parser("quality",
                               help="score given grasps on a mesh (e.g. the ground truth) with the same closure")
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
