"""Bad inputs, one table across every subcommand and the scenario loader.

Each case runs ``usn_drake.cli.main`` in-process (or ``load_scenario``) in a shared workspace
of real files -- a can's partial view as the camera sees it, real meshes, a checkpoint written
by ``save_checkpoint``, dataset manifests, earlier results of other commands -- each spoiled in
one way. Every case must end with exit status 2 (not an exception: in-process, a traceback
would be an uncaught exception), a message naming the culprit, and the workspace exactly as it
was: no new file, no half-written or stale output, no input changed (a hash of every file,
hidden ones included, before and after).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import trimesh

from usn_drake.cli import main

from conftest import DEFAULT_SCENARIO

BASE = str(DEFAULT_SCENARIO)


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]          # "{d}" is the workspace; argv[0] "load_scenario" calls the loader
    words: tuple[str, ...]         # all must appear in the message


def case(id: str, argv: str, *words: str) -> Case:
    return Case(id, tuple(argv.split()), words)


CLOUD = "{d}/can.npz"
GRASPS = "{d}/grasps_ok.json"
MESH = "{d}/box.obj"
DATA = "{d}/ds_ok"

CASES = [
    # --- run and the scenario files it reads -----------------------------------------------
    case("run-missing-scenario", "run {d}/nowhere.yaml --quiet", "nowhere.yaml", "not found"),
    case("run-unknown-key", "run {d}/typo.yaml --quiet", "typo.yaml", "simulation_durashun", "unknown key"),
    case("run-not-yaml", "run {d}/junk.yaml --quiet", "junk.yaml:2:1: not valid YAML", "found '<stream end>'"),
    case("run-overlay-mu", f"run {BASE} {{d}}/ov_mu.yaml --quiet", "ov_mu.yaml:3", "grasping.mu"),
    case("run-overlay-settle", f"run {BASE} {{d}}/ov_settle.yaml --quiet", "ov_settle.yaml",
         "perception.settle_time"),
    case("run-overlay-min-points", f"run {BASE} {{d}}/ov_min_points.yaml --quiet", "ov_min_points.yaml",
         "perception.min_points", "got 1"),
    case("run-overlay-seed", f"run {BASE} {{d}}/ov_seed.yaml --quiet", "ov_seed.yaml", "random_seed"),
    case("run-overlay-checkpoint-not-one", f"run {BASE} {{d}}/ov_ckpt_text.yaml --out {{d}}/new_run --quiet",
         "ov_ckpt_text.yaml", "completion.checkpoint", "junk.yaml", "not a readable checkpoint"),
    case("run-overlay-checkpoint-kind", f"run {BASE} {{d}}/ov_ckpt_kind.yaml --out {{d}}/new_run --quiet",
         "ov_ckpt_kind.yaml", "completion.checkpoint (va)", "small_usn.pt", "'usn' network"),
    case("run-overlay-samples", f"run {BASE} {{d}}/ov_samples.yaml --quiet", "ov_samples.yaml",
         "completion.samples"),
    case("run-overlay-memory", f"run {BASE} {{d}}/ov_memory.yaml --quiet", "ov_memory.yaml",
         "completion.samples 256 with grasping.candidates 20000", "GiB"),
    case("run-overlay-mm-mesh", f"run {BASE} {{d}}/ov_mm_mesh.yaml --quiet", "ov_mm_mesh.yaml", "box_mm.obj",
         "millimetres"),
    case("run-overlay-open-mesh", f"run {BASE} {{d}}/ov_open_mesh.yaml --quiet", "ov_open_mesh.yaml",
         "box_open.obj", "not watertight"),
    case("run-out-is-a-file", f"run {BASE} --out {{d}}/a_file.txt --quiet", "a_file.txt", "not a folder"),
    case("run-out-foreign-folder", f"run {BASE} --out {{d}}/mine --quiet", "mine", "not a usn-drake result"),
    case("run-out-complete-result", f"run {BASE} --out {{d}}/complete_result --quiet", "complete_result",
         "holds a `complete` result"),
    case("run-out-holds-scenario", "run {d}/scen_in/s.yaml --out {d}/scen_in --quiet", "scen_in",
         "holds the input"),
    case("run-html-png", f"run {BASE} --out {{d}}/new_run --html {{d}}/x.png --quiet", "x.png", ".html"),
    case("run-timeout-without-hardware", f"run {BASE} --out {{d}}/new_run --first-message-timeout 2 --quiet",
         "--first-message-timeout", "only with --hardware"),
    case("run-timeout-zero", f"run {BASE} --out {{d}}/new_run --hardware --first-message-timeout 0 --quiet",
         "--first-message-timeout", "above 0"),
    case("objects-extra-argument", "objects extra", "unrecognized arguments: extra"),
    # --- loopback-robot ----------------------------------------------------------------------
    case("loopback-unknown-key", "loopback-robot {d}/typo.yaml --quiet", "typo.yaml", "simulation_durashun",
         "unknown key"),
    case("loopback-report-not-json", f"loopback-robot {BASE} --report {{d}}/report.txt --quiet", "report.txt",
         ".json"),
    case("loopback-memq-bus", f"loopback-robot {BASE} --bus memq://x --quiet", "--bus memq://x", "udpm://"),
    case("loopback-duration-zero", f"loopback-robot {BASE} --duration 0 --quiet", "--duration", "above 0"),
    # --- data make ---------------------------------------------------------------------------
    case("make-out-is-a-file", "data make --out {d}/a_file.txt", "a_file.txt", "not a folder"),
    case("make-out-foreign-folder", "data make --out {d}/mine", "mine", "not a usn-drake result"),
    case("make-out-run-result", "data make --out {d}/run_result", "run_result", "holds a `run` result"),
    case("make-out-other-settings", "data make --out {d}/ds_ok --procedural 3", "ds_ok", "other settings"),
    case("make-out-bad-manifest", "data make --out {d}/ds_badjson", "dataset.json", "not valid JSON"),
    case("make-no-objects", "data make --out {d}/new_ds --procedural 0 --no-ycb", "no training objects", "--meshes"),
    case("make-meshes-missing", "data make --out {d}/new_ds --meshes {d}/gone_dir", "--meshes", "gone_dir",
         "no such file"),
    case("make-meshes-empty-folder", "data make --out {d}/new_ds --meshes-holdout {d}/mine", "--meshes-holdout",
         "mine", "no mesh files"),
    case("make-meshes-mm", "data make --out {d}/new_ds --meshes {d}/box.obj,{d}/box_mm.obj", "box_mm.obj",
         "millimetres"),
    case("make-meshes-open", "data make --out {d}/new_ds --meshes {d}/box_open.obj", "box_open.obj", "watertight"),
    case("make-views-meshes-alone", "data make --out {d}/new_ds --views-meshes 40", "--views-meshes", "--meshes"),
    case("make-views-ycb-without-ycb", "data make --out {d}/new_ds --no-ycb --views-ycb 40", "--views-ycb", "--no-ycb"),
    case("make-augment-fraction-alone", "data make --out {d}/new_ds --augment-fraction 0.5", "--augment-fraction",
         "without --augment"),
    case("make-augment-fraction-range", "data make --out {d}/new_ds --augment --augment-fraction 1.5",
         "--augment-fraction", "[0, 1]"),
    case("make-meshes-both-sides", "data make --out {d}/new_ds --meshes {d}/box.obj --meshes-holdout {d}/box.obj",
         "box.obj", "both a training mesh and a holdout mesh"),
    case("make-seed-negative", "data make --out {d}/new_ds --seed -1", "--seed", "'-1'"),
    case("make-seed-huge", "data make --out {d}/new_ds --seed 1099511627776", "--seed", "1099511627776"),
    case("make-bad-split", "data make --out {d}/new_ds --splits train,bogus", "--splits", "'bogus'"),
    case("make-shard-size-0", "data make --out {d}/new_ds --shard-size 0", "--shard-size"),
    case("make-views-negative", "data make --out {d}/new_ds --views-holdout-model -1", "--views-holdout-model"),
    # --- data show (dataset.json checks) -----------------------------------------------------
    case("show-missing-folder", "data show --data {d}/nowhere_ds --out {d}/s.png", "nowhere_ds",
         "no dataset.json"),
    case("show-no-manifest", "data show --data {d}/mine --out {d}/s.png", "mine", "no dataset.json"),
    case("show-data-is-file", "data show --data {d}/a_file.txt --out {d}/s.png", "a_file.txt", "is a file"),
    case("show-manifest-not-json", "data show --data {d}/ds_badjson --out {d}/s.png", "ds_badjson/dataset.json",
         "not valid JSON"),
    case("show-manifest-version", "data show --data {d}/ds_version --out {d}/s.png", "ds_version/dataset.json",
         "version"),
    case("show-manifest-no-spec", "data show --data {d}/ds_nospec --out {d}/s.png", "ds_nospec/dataset.json",
         "spec"),
    case("show-manifest-grid", "data show --data {d}/ds_grid --out {d}/s.png", "spec.grid_size", "'forty'"),
    case("show-manifest-examples", "data show --data {d}/ds_examples --out {d}/s.png",
         "splits.train.examples", "-3"),
    case("show-manifest-objects", "data show --data {d}/ds_objects --out {d}/s.png", "objects.train"),
    case("show-manifest-list", "data show --data {d}/ds_list --out {d}/s.png", "ds_list/dataset.json",
         "expected an object"),
    case("show-unknown-split", "data show --data {d}/ds_ok --split nope --out {d}/s.png", "no split 'nope'"),
    case("show-missing-shard", "data show --data {d}/ds_ok --out {d}/s.png", "shard-00000.npz", "missing shard"),
    case("show-out-json", "data show --data {d}/ds_ok --out {d}/s.json", "s.json", "must end in .png"),
    case("show-out-folder", "data show --data {d}/ds_ok --out {d}/dir.png", "dir.png", "is a folder"),
    case("show-out-in-run", "data show --data {d}/ds_ok --out {d}/run_result/x.png", "run_result",
         "inside a `run` result folder"),
    case("show-index-negative", "data show --data {d}/ds_ok --index -1 --out {d}/s.png", "--index"),
    # --- complete: clouds --------------------------------------------------------------------
    case("complete-missing-cloud", "complete --cloud {d}/nowhere.npy --out {d}/o", "nowhere.npy", "not found"),
    case("complete-cloud-is-folder", "complete --cloud {d}/mine --out {d}/o", "mine", "is a folder"),
    case("complete-int-cloud", "complete --cloud {d}/int.npy --out {d}/o", "int.npy", "integer", "int64"),
    case("complete-mm-cloud", "complete --cloud {d}/mm.npy --out {d}/o", "mm.npy", "millimetres"),
    case("complete-km-cloud", "complete --cloud {d}/huge.npy --out {d}/o", "huge.npy", "crop it"),
    case("complete-speck-cloud", "complete --cloud {d}/speck.npy --out {d}/o", "speck.npy", "metres"),
    case("complete-1-point", "complete --cloud {d}/one.npy --out {d}/o", "one.npy", "only 1 distinct"),
    case("complete-5-points", "complete --cloud {d}/five.npy --out {d}/o", "five.npy", "only 5 distinct"),
    case("complete-5-points-repeated", "complete --cloud {d}/five_x100.npy --out {d}/o", "five_x100.npy",
         "only 5 distinct", "500 rows"),
    case("complete-all-nan", "complete --cloud {d}/nan.npy --out {d}/o", "nan.npy", "no finite points"),
    case("complete-partial-nan-row", "complete --cloud {d}/half_nan.npy --out {d}/o", "half_nan.npy", "row 7",
         "partly non-finite"),
    case("complete-text-as-npy", "complete --cloud {d}/text.npy --out {d}/o", "text.npy", "but text",
         "numpy.loadtxt"),
    case("complete-text-as-npz", "complete --cloud {d}/text.npz --out {d}/o", "text.npz", "but text"),
    case("complete-junk-npy", "complete --cloud {d}/junk.npy --out {d}/o", "junk.npy", "not a NumPy .npy"),
    case("complete-2-columns", "complete --cloud {d}/two_cols.npy --out {d}/o", "two_cols.npy", "Nx3"),
    case("complete-1-d", "complete --cloud {d}/flat.npy --out {d}/o", "flat.npy", "Nx3"),
    case("complete-structured", "complete --cloud {d}/structured.npy --out {d}/o", "structured.npy", "dtype"),
    case("complete-complex", "complete --cloud {d}/complex.npy --out {d}/o", "complex.npy", "complex128"),
    case("complete-bool", "complete --cloud {d}/bool.npy --out {d}/o", "bool.npy", "dtype bool"),
    case("complete-empty", "complete --cloud {d}/empty.npy --out {d}/o", "empty.npy", "no finite points"),
    case("complete-npz-no-points", "complete --cloud {d}/no_points.npz --out {d}/o", "no_points.npz",
         "'points'"),
    case("complete-npz-pose-scaled", "complete --cloud {d}/pose_scaled.npz --out {d}/o", "pose_scaled.npz",
         "not a proper rotation"),
    case("complete-npz-pose-nan", "complete --cloud {d}/pose_nan.npz --out {d}/o", "pose_nan.npz", "rigid"),
    case("complete-npz-pose-3x3", "complete --cloud {d}/pose_3x3.npz --out {d}/o", "pose_3x3.npz", "4x4"),
    case("complete-ply-bad-frame", "complete --cloud {d}/bad_frame.ply --out {d}/o", "bad_frame.ply",
         "'sideways'"),
    case("complete-unknown-format", "complete --cloud {d}/cloud.xyz --out {d}/o", "cloud.xyz", "'.xyz'"),
    # --- complete: requests and outputs ------------------------------------------------------
    case("complete-samples-0", f"complete --cloud {CLOUD} --samples 0 --out {{d}}/o", "--samples"),
    case("complete-samples-memory", f"complete --cloud {CLOUD} --samples 1000000 --out {{d}}/o",
         "--samples 1000000", "GiB"),
    case("complete-seed-negative", f"complete --cloud {CLOUD} --seed -1 --out {{d}}/o", "--seed", "'-1'"),
    case("complete-seed-2^32", f"complete --cloud {CLOUD} --seed 4294967296 --out {{d}}/o", "--seed",
         "4294967296"),
    case("complete-checkpoint-missing", f"complete --cloud {CLOUD} --checkpoint {{d}}/none.pt --out {{d}}/o",
         "none.pt", "not found"),
    case("complete-checkpoint-text", f"complete --cloud {CLOUD} --checkpoint {{d}}/a_file.txt --out {{d}}/o",
         "a_file.txt", "not a readable checkpoint"),
    case("complete-checkpoint-json", f"complete --cloud {CLOUD} --checkpoint {{d}}/ck.json --out {{d}}/o", "ck.json",
         "not a usn-drake checkpoint"),
    case("complete-checkpoint-wrong-kind",
         f"complete --cloud {CLOUD} --method va --checkpoint {{d}}/small_usn.pt --out {{d}}/o", "small_usn.pt",
         "'usn' network"),
    case("complete-out-is-a-file", f"complete --cloud {CLOUD} --out {{d}}/a_file.txt", "a_file.txt",
         "not a folder"),
    case("complete-out-run-result", f"complete --cloud {CLOUD} --out {{d}}/run_result", "run_result",
         "holds a `run` result"),
    case("complete-out-foreign", f"complete --cloud {CLOUD} --out {{d}}/mine", "mine", "not a usn-drake result"),
    case("complete-out-holds-cloud", "complete --cloud {d}/cloud_in/c.npz --out {d}/cloud_in", "cloud_in",
         "holds the input"),
    case("complete-out-is-cloud", f"complete --cloud {CLOUD} --out {CLOUD}", "can.npz", "not a folder"),
    # --- grasp -------------------------------------------------------------------------------
    case("grasp-out-png", f"grasp --cloud {CLOUD} --out {{d}}/g.png", "g.png", "must end in .json"),
    case("grasp-top-and-keep-all", f"grasp --cloud {CLOUD} --top 5 --keep-all --out {{d}}/g.json", "--top 5",
         "--keep-all", "give one"),
    case("grasp-out-is-cloud", f"grasp --cloud {CLOUD} --out {CLOUD}", "can.npz", "must end in .json"),
    case("grasp-out-is-checkpoint", f"grasp --cloud {CLOUD} --checkpoint {{d}}/ck.json --out {{d}}/ck.json",
         "ck.json", "also an input"),
    case("grasp-out-in-run", f"grasp --cloud {CLOUD} --out {{d}}/run_result/grasps.json", "run_result",
         "inside a `run` result folder"),
    case("grasp-out-in-dataset", f"grasp --cloud {CLOUD} --out {{d}}/ds_ok/g.json", "ds_ok",
         "`data make` result"),
    case("grasp-out-folder", f"grasp --cloud {CLOUD} --out {{d}}/dir.json", "dir.json", "is a folder"),
    case("grasp-figure-folder", f"grasp --cloud {CLOUD} --out {{d}}/dir.json_fig.json", "dir.json_fig.png",
         "figure", "is a folder"),
    case("grasp-out-unwritable", f"grasp --cloud {CLOUD} --out {{d}}/a_file.txt/g.json", "a_file.txt",
         "is a file"),
    # /proc takes no new files, whoever runs the tests (root passes any permission-bit check there)
    case("grasp-out-proc", f"grasp --cloud {CLOUD} --out /proc/g.json", "/proc/g.json", "cannot write in /proc"),
    case("complete-out-proc", f"complete --cloud {CLOUD} --out /proc/usn_out", "/proc/usn_out",
         "cannot write in /proc"),
    case("run-html-proc", f"run {BASE} --out {{d}}/new_run --html /proc/x.html --quiet", "--html /proc/x.html",
         "cannot write in /proc"),
    case("grasp-mu-negative", f"grasp --cloud {CLOUD} --mu -1 --out {{d}}/g.json", "--mu", "'-1'"),
    case("grasp-mu-nan", f"grasp --cloud {CLOUD} --mu nan --out {{d}}/g.json", "--mu", "'nan'"),
    case("grasp-mu-inf", f"grasp --cloud {CLOUD} --mu inf --out {{d}}/g.json", "--mu", "'inf'"),
    case("grasp-candidates-0", f"grasp --cloud {CLOUD} --candidates 0 --out {{d}}/g.json", "--candidates"),
    case("grasp-memory", f"grasp --cloud {CLOUD} --samples 200 --candidates 20000 --out {{d}}/g.json",
         "--samples 200 with --candidates 20000", "GiB"),
    case("grasp-seed-negative", f"grasp --cloud {CLOUD} --seed -5 --out {{d}}/g.json", "--seed", "'-5'"),
    case("grasp-top-0", f"grasp --cloud {CLOUD} --top 0 --out {{d}}/g.json", "--top"),
    case("grasp-planner", f"grasp --cloud {CLOUD} --planner greedy --out {{d}}/g.json", "--planner", "'greedy'"),
    case("grasp-1-point", "grasp --cloud {d}/one.npy --out {d}/g.json", "one.npy", "only 1 distinct"),
    case("grasp-mm-cloud", "grasp --cloud {d}/mm.npy --out {d}/g.json", "mm.npy", "millimetres"),
    case("grasp-int-cloud", "grasp --cloud {d}/int.npy --out {d}/g.json", "int.npy", "integer"),
    # --- quality -----------------------------------------------------------------------------
    case("quality-grasps-missing", f"quality --mesh {MESH} --grasps {{d}}/none.json", "none.json", "not found"),
    case("quality-grasps-not-json", f"quality --mesh {MESH} --grasps {{d}}/a_file.txt", "a_file.txt",
         "not a grasps file"),
    case("quality-grasps-top-list", f"quality --mesh {MESH} --grasps {{d}}/g_list.json", "g_list.json",
         "\"grasps\" list"),
    case("quality-grasps-no-key", f"quality --mesh {MESH} --grasps {{d}}/g_nokey.json", "g_nokey.json",
         "\"grasps\" list"),
    case("quality-grasps-empty", f"quality --mesh {MESH} --grasps {{d}}/g_empty.json", "g_empty.json", "empty"),
    case("quality-pose-nan", f"quality --mesh {MESH} --grasps {{d}}/g_nan.json", "g_nan.json", "grasps[1]",
         "X_WP must be finite"),
    case("quality-pose-scaled", f"quality --mesh {MESH} --grasps {{d}}/g_scaled.json", "g_scaled.json",
         "grasps[0]", "proper rotation"),
    case("quality-pose-sheared", f"quality --mesh {MESH} --grasps {{d}}/g_sheared.json", "g_sheared.json",
         "proper rotation"),
    case("quality-pose-mirrored", f"quality --mesh {MESH} --grasps {{d}}/g_mirror.json", "g_mirror.json",
         "proper rotation"),
    case("quality-pose-bottom-row", f"quality --mesh {MESH} --grasps {{d}}/g_bottom.json", "g_bottom.json",
         "bottom row"),
    case("quality-pose-3x3", f"quality --mesh {MESH} --grasps {{d}}/g_3x3.json", "g_3x3.json", "4x4"),
    case("quality-pose-text", f"quality --mesh {MESH} --grasps {{d}}/g_text.json", "g_text.json", "X_WP"),
    case("quality-spread-nan", f"quality --mesh {MESH} --grasps {{d}}/g_spread.json", "g_spread.json", "spread"),
    case("quality-spread-missing", f"quality --mesh {MESH} --grasps {{d}}/g_nospread.json", "g_nospread.json",
         "'spread'"),
    case("quality-mesh-missing", f"quality --mesh {{d}}/none.obj --grasps {GRASPS}", "none.obj", "not found"),
    case("quality-mesh-mm", f"quality --mesh {{d}}/box_mm.obj --grasps {GRASPS}", "box_mm.obj", "millimetres"),
    case("quality-mesh-open", f"quality --mesh {{d}}/box_open.obj --grasps {GRASPS}", "box_open.obj",
         "not watertight"),
    case("quality-mesh-tiny", f"quality --mesh {{d}}/box_tiny.obj --grasps {GRASPS}", "box_tiny.obj", "metres"),
    case("quality-mesh-text", f"quality --mesh {{d}}/junk.obj --grasps {GRASPS}", "junk.obj"),
    case("quality-out-png", f"quality --mesh {MESH} --grasps {GRASPS} --out {{d}}/q.png", "q.png", ".json"),
    case("quality-out-is-grasps", f"quality --mesh {MESH} --grasps {GRASPS} --out {GRASPS}", "grasps_ok.json",
         "also an input"),
    case("quality-out-in-complete", f"quality --mesh {MESH} --grasps {GRASPS} --out {{d}}/complete_result/q.json",
         "complete_result", "inside a `complete` result folder"),
    case("quality-mu-negative", f"quality --mesh {MESH} --grasps {GRASPS} --mu -1", "--mu"),
    case("quality-torsion-radius-too-big", f"quality --mesh {MESH} --grasps {GRASPS} --torsion-radius 0.5",
         "--torsion-radius", "0.5"),
    case("quality-show-0", f"quality --mesh {MESH} --grasps {GRASPS} --show 0", "--show"),
    # --- train -------------------------------------------------------------------------------
    case("train-data-missing", "train --data {d}/nowhere_ds --out {d}/t", "nowhere_ds", "no dataset.json"),
    case("train-data-bad-manifest", "train --data {d}/ds_examples --out {d}/t", "splits.train.examples"),
    case("train-device-missing", f"train --data {DATA} --device cuda:7 --out {{d}}/t", "--device 'cuda:7'"),
    case("train-device-unknown", f"train --data {DATA} --device tpu --out {{d}}/t", "--device 'tpu'"),
    case("train-device-nonsense", f"train --data {DATA} --device gpu0 --out {{d}}/t", "--device 'gpu0'"),
    case("train-resume-other-model", f"train --data {DATA} --model va --out {{d}}/train_run",
         "train_run/last.pt", "'usn' training run", "--model va"),
    case("train-resume-other-width", f"train --data {DATA} --width 0.5 --out {{d}}/train_run",
         "train_run/last.pt", "network options"),
    case("train-resume-corrupt", f"train --data {DATA} --out {{d}}/train_corrupt", "train_corrupt/last.pt",
         "not a readable checkpoint"),
    case("train-lr-0", f"train --data {DATA} --lr 0 --out {{d}}/t", "--lr"),
    case("train-lr-nan", f"train --data {DATA} --lr nan --out {{d}}/t", "--lr", "nan"),
    case("train-out-run-result", f"train --data {DATA} --out {{d}}/run_result", "run_result",
         "holds a `run` result"),
    case("train-out-is-file", f"train --data {DATA} --out {{d}}/a_file.txt", "a_file.txt", "not a folder"),
    case("train-out-holds-data", "train --data {d}/holder/ds_in --out {d}/holder", "holder", "holds the input"),
    case("train-epochs-0", f"train --data {DATA} --epochs 0 --out {{d}}/t", "--epochs"),
    case("train-export-png", f"train --data {DATA} --out {{d}}/t --export {{d}}/w.png", "--export", "w.png",
         ".pt"),
    case("train-seed-negative", f"train --data {DATA} --seed -3 --out {{d}}/t", "--seed"),
    case("train-init-other-width", f"train --data {DATA} --init {{d}}/small_usn.pt --width 0.25 --out {{d}}/t",
         "--width 0.25", "--init", "small_usn.pt", "width 0.125"),
    case("train-init-other-va-hidden",
         f"train --data {DATA} --model va --init {{d}}/small_va.pt --va-hidden 16,4 --out {{d}}/t",
         "--va-hidden", "--init", "small_va.pt", "(16, 8)"),
    case("train-init-other-kind", f"train --data {DATA} --model va --init {{d}}/small_usn.pt --out {{d}}/t",
         "--init", "small_usn.pt", "'usn' network", "--model va"),
    case("train-init-not-a-checkpoint", f"train --data {DATA} --init {{d}}/ck.json --out {{d}}/t", "ck.json",
         "not a usn-drake checkpoint"),
    # The same width as the checkpoint's is no conflict: the run gets as far as the (missing) data, and
    # the folders it made for its --out go again.
    case("train-init-same-width-then-missing-shard",
         f"train --data {DATA} --init {{d}}/small_usn.pt --width 0.125 --out {{d}}/new_parent/t",
         "shard-00000.npz", "missing shard"),
    case("train-va-hidden-text", f"train --data {DATA} --model va --va-hidden abc --out {{d}}/t", "--va-hidden",
         "'abc'"),
    case("train-va-hidden-negative", f"train --data {DATA} --model va --va-hidden 10,-5 --out {{d}}/t",
         "--va-hidden", "'10,-5'"),
    case("train-va-filters-for-usn", f"train --data {DATA} --va-filters 8 --out {{d}}/t", "--va-filters",
         "--model va"),
    # --- evaluate ----------------------------------------------------------------------------
    case("evaluate-data-missing", "evaluate --data {d}/nowhere_ds", "nowhere_ds", "no dataset.json"),
    case("evaluate-bad-manifest", "evaluate --data {d}/ds_grid", "spec.grid_size"),
    case("evaluate-out-png", f"evaluate --data {DATA} --out {{d}}/e.png", "e.png", ".json"),
    case("evaluate-out-in-dataset", f"evaluate --data {DATA} --out {DATA}/e.json", "ds_ok",
         "inside a `data make` result folder"),
    case("evaluate-usn-missing", f"evaluate --data {DATA} --usn {{d}}/none.pt --no-va", "none.pt", "not found"),
    case("evaluate-samples-0", f"evaluate --data {DATA} --samples 0", "--samples"),
    case("evaluate-limit-negative", f"evaluate --data {DATA} --limit -1", "--limit"),
    case("exp-usn-missing", "experiment jaccard --out {d}/new_exp --usn {d}/none.pt", "--usn", "none.pt",
         "not found"),
    case("exp-dropout-seed-negative", "experiment grasp-sim --out {d}/new_exp --dropout-seed -1", "--dropout-seed",
         "'-1'"),
    case("exp-seed-negative", "experiment grasp-sim --out {d}/new_exp --seed -2", "--seed", "'-2'"),
    case("exp-va-wrong-kind", "experiment grasp-sim --out {d}/new_exp --va {d}/small_usn.pt", "--va",
         "small_usn.pt", "'usn' network"),
    # --- bench -------------------------------------------------------------------------------
    case("bench-unknown", "bench everything", "'everything'"),
    case("bench-scenario-missing", "bench station --scenario {d}/nowhere.yaml", "nowhere.yaml", "not found"),
    case("bench-scenario-overlay-value", "bench station --scenario {d}/typo.yaml", "typo.yaml", "unknown key"),
    case("bench-out-png", "bench station --out {d}/b.png", "b.png", ".json"),
    case("bench-out-in-run", "bench meshing --out {d}/run_result/b.json", "run_result", "`run` result"),
    case("bench-fidelity-modulus", "bench fidelity --object-modulus -1", "--object-modulus", "above 0"),
    case("bench-fidelity-modulus-range", "bench fidelity --object-modulus 1e12", "--object-modulus", "between"),
    case("bench-fidelity-hold-loads-order", "bench fidelity --hold-loads 4,2", "--hold-loads", "increasing order"),
    case("bench-fidelity-hold-loads-text", "bench fidelity --hold-loads 1,x", "--hold-loads",
         "comma-separated numbers"),
    case("bench-fidelity-hold-loads-nan", "bench fidelity --hold-loads nan", "--hold-loads", "finite numbers"),
    case("bench-fidelity-hold-loads-close", "bench fidelity --hold-loads 1,1.0000001", "--hold-loads",
         "too close to tell apart"),
    case("bench-repeats-0", "bench meshing --repeats 0", "--repeats"),
    # --- the scenario loader: an overlay's value is reported against the overlay ---------------
    case("loader-overlay-rotation", "load_scenario {d}/ov_rotation.yaml", "ov_rotation.yaml:4",
         "trial.rotation_deg"),
    case("loader-overlay-unknown-key", "load_scenario {d}/ov_typo.yaml", "ov_typo.yaml", "tabel_margin"),
    case("loader-overlay-not-yaml", "load_scenario {d}/junk.yaml", "junk.yaml", "not valid YAML"),
    case("loader-overlay-mesh-missing", "load_scenario {d}/ov_mesh_missing.yaml", "ov_mesh_missing.yaml",
         "object.mesh_file", "not found"),
    case("loader-overlay-depth-off", "load_scenario {d}/ov_depth.yaml", "ov_depth.yaml",
         "cameras.camera_left.depth"),
    case("loader-overlay-top", "load_scenario {d}/ov_top.yaml", "ov_top.yaml", "grasping.top"),
    case("loader-overlay-table-margin", "load_scenario {d}/ov_margin.yaml", "ov_margin.yaml",
         "perception.table_margin"),
    case("loader-overlay-density", "load_scenario {d}/ov_density.yaml", "ov_density.yaml:3", "object.density"),
    case("loader-overlay-modulus", "load_scenario {d}/ov_modulus.yaml", "ov_modulus.yaml",
         "object.hydroelastic_modulus"),
    case("loader-overlay-workspace", "load_scenario {d}/ov_workspace.yaml", "ov_workspace.yaml",
         "perception.workspace_min"),
    case("loader-overlay-camera", "load_scenario {d}/ov_camera.yaml", "ov_camera.yaml", "'camera_top'"),
    case("loader-first-of-two-overlays", "load_scenario {d}/ov_mu.yaml {d}/ov_fine.yaml", "ov_mu.yaml:3",
         "grasping.mu"),
    case("loader-base-value-under-overlay", "load_scenario-alone {d}/mm_scenario.yaml {d}/ov_fine.yaml",
         "mm_scenario.yaml:", "object.mesh_file", "box_mm.obj"),
    case("loader-base-mm-mesh", "load_scenario-alone {d}/mm_scenario.yaml", "mm_scenario.yaml", "box_mm.obj",
         "millimetres"),
]


def _overlay(text: str) -> str:
    return "# an overlay for default.yaml\n" + text


def _grasp(X: np.ndarray, spread: float = 0.3) -> dict:
    return {"X_WP": np.asarray(X, float).tolist(), "spread": spread}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """Every file the cases read, each spoiled in one way, plus earlier results of other commands."""
    from usn_drake.completion.checkpoints import save_checkpoint
    from usn_drake.completion.networks import USN, VA, USNConfig, VAConfig
    from usn_drake.data.views import look_at, render_partial_view
    from usn_drake.geometry.cloud_io import ply_with_frame

    d = tmp_path_factory.mktemp("bad")
    can = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=64)
    can.apply_translation([0.55, 0.0, 0.06])
    X_WC = look_at([0.55, 0.65, 0.40], [0.55, 0.0, 0.06])
    points = render_partial_view(can, X_WC).points_W
    np.savez(d / "can.npz", points=points, X_WC=X_WC)
    p_C = (points - X_WC[:3, 3]) @ X_WC[:3, :3]                        # camera frame, metres
    clouds = {
        "int": np.round(p_C * 1000).astype(np.int64), "mm": p_C * 1000, "huge": p_C * 1e5, "speck": p_C * 1e-3,
        "one": p_C[:1], "five": p_C[:5], "five_x100": np.tile(p_C[:5], (100, 1)), "nan": np.full((100, 3), np.nan),
        "two_cols": p_C[:, :2], "flat": p_C.ravel(), "complex": p_C.astype(complex), "bool": p_C > 0,
        "empty": np.zeros((0, 3)),
    }
    half = p_C.copy()
    half[7, 2] = np.nan
    clouds["half_nan"] = half
    for name, array in clouds.items():
        np.save(d / f"{name}.npy", array)
    structured = np.zeros(100, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    np.save(d / "structured.npy", structured)
    (d / "text.npy").write_text("0.1 0.2 0.5\n0.1 0.3 0.5\n")
    (d / "text.npz").write_text("x,y,z\n0.1,0.2,0.5\n")
    (d / "junk.npy").write_bytes(bytes(range(256)))
    (d / "cloud.xyz").write_text("0 0 0\n")
    np.savez(d / "no_points.npz", xyz=p_C)
    scaled = X_WC.copy()
    scaled[:3, :3] *= 2
    np.savez(d / "pose_scaled.npz", points=points, X_WC=scaled)
    nan_pose = X_WC.copy()
    nan_pose[0, 3] = np.nan
    np.savez(d / "pose_nan.npz", points=points, X_WC=nan_pose)
    np.savez(d / "pose_3x3.npz", points=points, X_WC=X_WC[:3, :3])
    ply = ply_with_frame(trimesh.PointCloud(points).export(file_type="ply"), "world", X_WC)
    (d / "bad_frame.ply").write_bytes(ply.replace(b"frame world", b"frame sideways"))
    (d / "cloud_in").mkdir()
    np.savez(d / "cloud_in" / "c.npz", points=points, X_WC=X_WC)
    (d / "ck.json").write_text("{}")

    # Meshes: a box in metres, in millimetres, a thousandth of it, one with a hole, and text.
    box = trimesh.creation.box(extents=[0.06, 0.08, 0.1])
    box.export(d / "box.obj")
    box.copy().apply_scale(1000).export(d / "box_mm.obj")
    box.copy().apply_scale(0.005).export(d / "box_tiny.obj")
    open_box = box.copy()
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)
    open_box.export(d / "box_open.obj")
    (d / "junk.obj").write_text("this is not a mesh\n")

    # Grasp files: a good one, then one spoiled per file.
    X = np.eye(4)
    X[:3, 3] = [0.0, 0.0, 0.05]
    good = [_grasp(X), _grasp(X @ np.diag([1.0, -1.0, -1.0, 1.0]))]
    (d / "grasps_ok.json").write_text(json.dumps({"grasps": good}))
    nan_grasp = good[1] | {"X_WP": [[float("nan")] * 4] * 4}
    bottom = X.copy()
    bottom[3] = [0.0, 0.0, 0.1, 1.0]
    sheared = X.copy()
    sheared[0, 1] = 0.3
    spoiled = {
        "g_list": good, "g_nokey": {"grasp": good}, "g_empty": {"grasps": []},
        "g_nan": {"grasps": [good[0], nan_grasp]}, "g_scaled": {"grasps": [_grasp(np.diag([2.0, 2, 2, 1]))]},
        "g_sheared": {"grasps": [_grasp(sheared)]}, "g_mirror": {"grasps": [_grasp(np.diag([-1.0, 1, 1, 1]))]},
        "g_bottom": {"grasps": [_grasp(bottom)]}, "g_3x3": {"grasps": [_grasp(np.eye(3))]},
        "g_text": {"grasps": [{"X_WP": "identity", "spread": 0.1}]},
        "g_spread": {"grasps": [_grasp(X, float("nan"))]}, "g_nospread": {"grasps": [{"X_WP": X.tolist()}]},
    }
    for name, doc in spoiled.items():
        (d / f"{name}.json").write_text(json.dumps(doc))           # json writes NaN as NaN

    # Folders: someone's own files, earlier results of `run` and `complete`, datasets.
    (d / "a_file.txt").write_text("not a folder, not a checkpoint, not json")
    (d / "mine").mkdir()
    (d / "mine" / "notes.md").write_text("mine")
    (d / "mine" / "ds").mkdir()
    (d / "dir.png").mkdir()
    (d / "dir.json").mkdir()
    (d / "dir.json_fig.png").mkdir()
    (d / "run_result").mkdir()
    (d / "run_result" / "summary.json").write_text(json.dumps({"stages_run": ["perception"]}))
    (d / "run_result" / "grasps.json").write_text(json.dumps({"grasps": good}))
    (d / "complete_result").mkdir()
    (d / "complete_result" / "summary.json").write_text(json.dumps({"command": "complete", "cloud": "c.npz"}))
    (d / "complete_result" / "sample_00.obj").write_text("o\n")
    spec = {"grid_size": 40, "seed": 0, "procedural_per_family": 1}
    manifest = {"version": 1, "spec": spec, "complete": True, "splits": {"train": {"examples": 1, "shards": 1}},
                "objects": {"train": ["proc_box_0"]}}
    manifests = {
        "ds_ok": manifest, "ds_version": manifest | {"version": 7}, "ds_nospec": {k: v for k, v in manifest.items()
                                                                                 if k != "spec"},
        "ds_grid": manifest | {"spec": spec | {"grid_size": "forty"}},
        "ds_examples": manifest | {"splits": {"train": {"examples": -3, "shards": 1}}},
        "ds_objects": manifest | {"objects": {}}, "ds_list": [manifest],
    }
    for name, doc in manifests.items():
        (d / name).mkdir()
        (d / name / "dataset.json").write_text(json.dumps(doc))
    (d / "holder" / "ds_in").mkdir(parents=True)
    (d / "holder" / "ds_in" / "dataset.json").write_text(json.dumps(manifest))
    (d / "ds_badjson").mkdir()
    (d / "ds_badjson" / "dataset.json").write_text('{"version": 1, "spec": {')

    # Checkpoints: a small real USN, a training run of it, and a corrupt one.
    small = USN(USNConfig(width=0.125))
    save_checkpoint(d / "small_usn.pt", small)
    save_checkpoint(d / "small_va.pt", VA(VAConfig(filters=4, hidden=(16, 8))))
    (d / "train_run").mkdir()
    save_checkpoint(d / "train_run" / "last.pt", small, extra={
        "train_config": {"model": "usn", "network": {"width": 0.125}, "data": str(d / "ds_ok")}, "epoch": 0})
    (d / "train_corrupt").mkdir()
    (d / "train_corrupt" / "last.pt").write_bytes(b"PK\x03\x04 truncated")

    # Scenario files.
    (d / "typo.yaml").write_text(DEFAULT_SCENARIO.read_text() + "\nsimulation_durashun: 2.0\n")
    (d / "junk.yaml").write_text("grasping: [mu: {\n")
    (d / "scen_in").mkdir()
    (d / "scen_in" / "s.yaml").write_text(DEFAULT_SCENARIO.read_text())
    overlays = {
        "ov_mu": "grasping:\n  mu: -1.0\n", "ov_settle": "perception:\n  settle_time: -0.5\n",
        "ov_min_points": "perception:\n  min_points: 1\n", "ov_seed": "random_seed: -4\n",
        "ov_samples": "completion:\n  samples: 100000\n",
        "ov_memory": "completion:\n  samples: 256\ngrasping:\n  candidates: 20000\n",
        "ov_mm_mesh": "object:\n  source: mesh\n  mesh_file: box_mm.obj\n",
        "ov_open_mesh": "object:\n  source: mesh\n  mesh_file: box_open.obj\n",
        "ov_rotation": "trial:\n  lift_height: 0.1\n  rotation_deg: 400\n",
        "ov_typo": "perception:\n  tabel_margin: 0.01\n",
        "ov_mesh_missing": "object:\n  source: mesh\n  mesh_file: gone.obj\n",
        "ov_depth": "cameras:\n  camera_left:\n    name: camera_left\n    depth: false\n",
        "ov_top": "grasping:\n  top: 0\n", "ov_margin": "perception:\n  table_margin: -0.01\n",
        "ov_density": "object:\n  density: 0.0\n", "ov_modulus": "object:\n  hydroelastic_modulus: -5.0e5\n",
        "ov_workspace": "perception:\n  workspace_min: [1.0, 1.0, 1.0]\n",
        "ov_camera": "perception:\n  camera: camera_top\n", "ov_fine": "grasping:\n  top: 5\n",
        "ov_ckpt_text": "completion:\n  checkpoint: junk.yaml\n",
        "ov_ckpt_kind": "completion:\n  method: va\n  checkpoint: small_usn.pt\n",
    }
    for name, text in overlays.items():
        (d / f"{name}.yaml").write_text(_overlay(text))
    # A whole scenario whose object is the mm mesh (its own `object:` block, not a second one).
    base_object = "object:\n  source: ycb\n  name: 006_mustard_bottle\n"
    assert base_object in DEFAULT_SCENARIO.read_text()
    (d / "mm_scenario.yaml").write_text(DEFAULT_SCENARIO.read_text().replace(
        base_object, "object:\n  source: mesh\n  mesh_file: box_mm.obj\n"))
    return d


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` (hidden ones too) with a hash of each file's bytes."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames:
            out[os.path.relpath(os.path.join(dirpath, name), root)] = "dir"
        for name in filenames:
            path = os.path.join(dirpath, name)
            out[os.path.relpath(path, root)] = hashlib.sha1(Path(path).read_bytes()).hexdigest()
    return out


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_cleanly(c: Case, workspace: Path, monkeypatch, capsys):
    monkeypatch.chdir(workspace)          # default outputs (runs/..., <split>-<index>.png) land here
    argv = [a.replace("{d}", str(workspace)) for a in c.argv]
    before = _snapshot(workspace)
    if argv[0].startswith("load_scenario"):
        from usn_drake.station.scenario import load_scenario
        from usn_drake.station.yaml_check import ScenarioError

        files = argv[1:] if argv[0] == "load_scenario-alone" else [BASE, *argv[1:]]
        with pytest.raises(ScenarioError) as info:
            load_scenario(*files)
        status, message = 2, str(info.value)
        if argv[0] == "load_scenario":
            assert "default.yaml" not in message        # the overlay set it, so the overlay is named
        assert "ov_fine.yaml" not in message             # a later overlay that set nothing wrong
    else:
        try:
            status = main(argv)
        except SystemExit as exc:     # argparse: usage and "error: argument --x: ..." on stderr
            status = exc.code
        message = capsys.readouterr().err
    assert status == 2, message
    assert "Traceback" not in message
    for word in c.words:
        assert word in message, f"{word!r} not in: {message}"
    assert _snapshot(workspace) == before


def test_the_table_is_large_and_covers_every_subcommand():
    commands = {c.argv[0] if c.argv[0] != "data" else " ".join(c.argv[:2]) for c in CASES}
    commands = {"load_scenario" if c.startswith("load_scenario") else c for c in commands}
    assert commands == {"run", "objects", "data make", "data show", "complete", "grasp", "quality", "train",
                        "evaluate", "bench", "experiment", "loopback-robot", "load_scenario"}
    assert len(CASES) >= 80 and len({c.id for c in CASES}) == len(CASES)


# --- what the commands say when the input is fine but easy to misread ---------------------------

def test_a_file_that_is_no_checkpoint_gets_no_torch_advice(workspace: Path, tmp_path, capsys):
    """torch's message advises ``weights_only=False``, which would run the file's code."""
    status = main(["complete", "--cloud", f"{workspace}/can.npz", "--checkpoint", f"{workspace}/ck.json",
                   "--out", str(tmp_path / "o")])
    message = capsys.readouterr().err
    assert status == 2 and "ck.json: not a readable checkpoint: not a usn-drake checkpoint" in message
    assert "weights_only" not in message and not (tmp_path / "o").exists()


def test_va_hidden_takes_comma_separated_widths():
    from usn_drake.cli import build_parser

    args = build_parser().parse_args(["train", "--data", "d", "--model", "va", "--va-hidden", "1000, 128"])
    assert args.va_hidden == (1000, 128)


@pytest.mark.parametrize("method, samples, meshes", [("usn", "2", 2), ("sn", "5", 0)])
def test_complete_names_every_file_and_the_ignored_samples(method, samples, meshes, workspace: Path, tmp_path,
                                                           capsys):
    out = tmp_path / method
    assert main(["complete", "--cloud", f"{workspace}/can.npz", "--checkpoint", f"{workspace}/small_usn.pt",
                 "--method", method, "--samples", samples, "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert printed.err.count("--samples is ignored") == (method != "usn")
    wrote = next(line for line in printed.out.splitlines() if "wrote" in line)
    files = set(os.listdir(out))
    sample_meshes = {f for f in files if f.startswith("sample_")}
    assert len(sample_meshes) == meshes and "uncertainty.png" in files
    assert (f"{meshes} sample meshes" in wrote) == bool(meshes)
    for name in files - sample_meshes:
        assert name in wrote, f"{name} not in: {wrote}"


def test_grasp_names_its_figure_and_the_anneal_chains(workspace: Path, tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["grasp", "--cloud", f"{workspace}/can.npz", "--checkpoint", f"{workspace}/small_usn.pt",
                 "--method", "sn", "--planner", "anneal", "--candidates", "100", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    assert "--samples" not in printed.err            # not given: nothing to ignore
    assert "--planner anneal runs 5 chains" in printed.err
    doc = json.loads(out.read_text())
    assert doc["candidates"] == 5
    assert doc["checkpoint"] == f"{workspace}/small_usn.pt"   # which network planned them
    assert f"wrote {out} and {tmp_path / 'g.png'}" in printed.out and (tmp_path / "g.png").is_file()


def test_grasp_says_when_the_grid_rounds_the_candidates(workspace: Path, tmp_path, capsys):
    """The uniform grid is whole: 100 asked makes 96, and the user is told, not left to notice."""
    out = tmp_path / "g.json"
    assert main(["grasp", "--cloud", f"{workspace}/can.npz", "--checkpoint", f"{workspace}/small_usn.pt",
                 "--method", "sn", "--candidates", "100", "--no-plot", "--out", str(out)]) == 0
    made = json.loads(out.read_text())["candidates"]
    assert made != 100
    assert f"--candidates 100 made {made} candidates" in capsys.readouterr().err


def test_quality_summary_shows_grasps_that_missed_the_mesh(workspace: Path, tmp_path, capsys):
    assert main(["quality", "--mesh", f"{workspace}/box.obj", "--grasps", f"{workspace}/grasps_ok.json"]) == 0
    assert "2 grasps scored on" in capsys.readouterr().out.splitlines()[-1]
    far = np.eye(4)
    far[:3, 3] = [3.0, 3.0, 3.0]                     # e.g. planned on another object, or another frame
    (tmp_path / "far.json").write_text(json.dumps({"grasps": [_grasp(far)] * 3}))
    assert main(["quality", "--mesh", f"{workspace}/box.obj", "--grasps", str(tmp_path / "far.json")]) == 0
    summary = capsys.readouterr().out.splitlines()[-1]
    assert "3 grasps scored" in summary and "0 with epsilon > 0" in summary and "0 touched the mesh" in summary


@pytest.mark.parametrize("command, option", [
    ("grasp", "--cloud"), ("grasp", "--samples"), ("grasp", "--candidates"), ("grasp", "--seed"),
    ("grasp", "--checkpoint"), ("grasp", "--out"), ("grasp", "--planner"), ("complete", "--samples"),
    ("quality", "--show"), ("data show", "--split"), ("data show", "--index"), ("data make", "--procedural"),
    ("data make", "--views"), ("experiment jaccard", "--limit")])
def test_options_say_what_they_do_and_their_default(command: str, option: str):
    import argparse

    from usn_drake.cli import build_parser

    parser = build_parser()
    for name in command.split():
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    action = next(a for a in parser._actions if option in a.option_strings)
    text = (action.help or "") % {"default": action.default}
    expected = {"--cloud": ".npz", "--limit": "stored ones included", "--out": "default: ./grasps.json",
                "--planner": "--candidates / 20"}.get(option, "default")
    assert expected in text, f"{command} {option}: {text!r}"


def test_every_option_of_every_command_has_help():
    """`usn-drake X --help` explains every option (a new option without help fails here)."""
    import argparse

    from usn_drake.cli import build_parser

    missing = []

    def walk(parser, name):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, subparser in action.choices.items():
                    walk(subparser, f"{name} {sub}")
            elif action.dest != "help" and not (action.help or "").strip():
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")

    walk(build_parser(), "usn-drake")
    assert not missing, missing


def test_a_broken_shipped_checkpoint_is_named_as_such(workspace: Path, tmp_path, monkeypatch, capsys):
    """No completion.checkpoint in the scenario: the shipped file is at fault (e.g. a Git LFS
    pointer never pulled), and the error says so rather than blaming a key nobody set."""
    from usn_drake.cli import main
    from usn_drake.completion import sampler

    pointer = tmp_path / "usn.pt"
    pointer.write_text("version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 1\n")
    monkeypatch.setitem(sampler.DEFAULT_CHECKPOINTS, "usn", pointer)
    assert main(["run", BASE, "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "the shipped usn checkpoint" in err and str(pointer) in err and "completion.checkpoint)" in err
    assert not (tmp_path / "run").exists()
