"""E3 on the user's own objects (``experiment trials --meshes``) and the shipped unseen set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

REPO = Path(__file__).resolve().parents[1]
UNSEEN = REPO / "models" / "objects" / "unseen"


def _boxes(folder: Path) -> Path:
    """Two small boxes: ``box_a`` (an .obj weighing 0.25 kg by its sidecar) and ``box_b`` (an .stl
    without one: density x volume)."""
    folder.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=[0.05, 0.05, 0.07]).export(folder / "box_a.obj")
    (folder / "box_a.json").write_text(json.dumps({"mass": 0.25}))
    trimesh.creation.box(extents=[0.04, 0.06, 0.06]).export(folder / "box_b.stl")
    return folder


def _args(*extra: str):
    from usn_drake.cli import build_parser

    return build_parser().parse_args(["experiment", "trials", "--out", "unused", *extra])


def test_mesh_items_keys_masses_and_their_scenarios(tmp_path):
    """Each file is the trial's mesh object, named by its stem, weighed by its sidecar or by the
    scenario's density (mass 0 in the overlay); the settings keep each file's digest and mass."""
    from usn_drake.experiments import trials
    from usn_drake.station.builder import mass_source, object_mass
    from usn_drake.station.scenario import SCENARIO_DIR, load_scenario

    folder = _boxes(tmp_path / "own")
    config = trials.TrialsConfig.from_args(_args("--meshes", str(folder), "--methods", "usn,oracle", "--yaws", "1"))
    its = dict(trials.items(config))
    assert list(its) == [f"{o}/{v}/yaw_000/{m}" for v in ("left", "across") for o in ("box_a", "box_b")
                         for m in ("usn", "oracle")]
    overlays = SCENARIO_DIR / "overlays"
    for key, source, mass in (("box_a/across/yaw_000/oracle", "sidecar", 0.25), ("box_b/left/yaw_000/usn", "density", 0.0)):
        p = its[key]
        assert (p["mass_source"], p["mass"]) == (source, mass)
        overlay = tmp_path / "o.yaml"
        overlay.write_text(trials.trial_overlay(p))
        s = load_scenario(p["scenario"], overlays / f"{p['view']}.yaml", overlays / "yaw_000.yaml", overlay)
        assert (s.object.source, s.object.name, s.object.mesh_file) == ("mesh", p["object"], p["mesh_file"])
        assert object_mass(s, p["object"]) == (mass or None)
        assert mass_source(s, p["object"]) == ("scenario" if mass else "density")
    settings = config.as_json()
    assert settings["objects"] == ["box_a", "box_b"] and settings["mesh_density"] == 500.0
    assert [(m["name"], m["mass_kg"], m["mass_source"], len(m["digest"])) for m in settings["meshes"]] == \
        [("box_a", 0.25, "sidecar", 16), ("box_b", None, "density", 16)]
    assert "meshes" not in trials.TrialsConfig().as_json()      # YCB folders' settings are as before


def test_meshes_and_objects_are_exclusive(tmp_path, capsys):
    from usn_drake.cli import main
    from usn_drake.experiments import trials
    from usn_drake.experiments.store import ExperimentError

    folder = _boxes(tmp_path / "own")
    with pytest.raises(ExperimentError, match="--meshes and --objects: give one or the other"):   # first: no trial
        trials.TrialsConfig.from_args(_args("--meshes", str(folder), "--objects", "025_mug"))
    assert main(["experiment", "trials", "--out", str(tmp_path / "e3"), "--meshes", str(folder),
                 "--objects", "025_mug"]) == 2
    assert "--meshes and --objects: give one or the other" in capsys.readouterr().err
    assert not (tmp_path / "e3").exists()


def test_a_bad_mesh_or_sidecar_is_named(tmp_path, capsys):
    """A mesh in millimetres, an open mesh, a sidecar that is not {"mass": kg}, two files of one
    stem: each named in one error, before any trial runs."""
    from usn_drake.cli import main

    folder = _boxes(tmp_path / "own")
    trimesh.creation.box(extents=[50.0, 50.0, 70.0]).export(folder / "millimetres.obj")
    open_box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)
    open_box.export(folder / "open.ply")
    (folder / "box_b.json").write_text(json.dumps({"mass": "heavy"}))
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(tmp_path / "box_a.obj")
    assert main(["experiment", "trials", "--out", str(tmp_path / "e3"),
                 "--meshes", f"{folder},{tmp_path / 'box_a.obj'}"]) == 2
    err = capsys.readouterr().err
    assert f"{folder / 'millimetres.obj'}: the mesh" in err and f"{folder / 'open.ply'}:" in err
    assert f"{folder / 'box_b.json'}: mass must be a number" in err
    assert f"{folder / 'box_a.obj'} and {tmp_path / 'box_a.obj'}: both would be the object 'box_a'" in err
    assert main(["experiment", "trials", "--out", str(tmp_path / "e3"), "--meshes", str(tmp_path / "nothing.obj")]) == 2
    assert f"--meshes {tmp_path / 'nothing.obj'}: no such file or folder" in capsys.readouterr().err


def test_a_resumed_folder_refuses_a_changed_mesh_or_mass(tmp_path):
    from usn_drake.experiments import trials
    from usn_drake.experiments.store import ExperimentError, ResultStore

    folder = _boxes(tmp_path / "own")

    def settings():
        return trials.TrialsConfig.from_args(_args("--meshes", str(folder), "--yaws", "1")).as_json()

    out = tmp_path / "e3"
    ResultStore(out, "trials", settings())
    trials.check_meshes_unchanged(out, settings())       # the same files: resumes
    (folder / "box_a.json").write_text(json.dumps({"mass": 0.3}))
    with pytest.raises(ExperimentError, match=r"box_a\.json: the mass changed since"):
        trials.check_meshes_unchanged(out, settings())
    (folder / "box_a.json").write_text(json.dumps({"mass": 0.25}))
    trimesh.creation.box(extents=[0.04, 0.06, 0.07]).export(folder / "box_b.stl")
    with pytest.raises(ExperimentError, match=r"box_b\.stl: changed since .*digest"):
        trials.check_meshes_unchanged(out, settings())


def test_the_report_gives_own_objects_their_own_table(tmp_path):
    """Mesh rows get a per-object table of their own (mass and its source, successes per method);
    rows from before the option count as YCB; no YCB name rule is applied to other names."""
    from usn_drake.experiments import trials

    def row(obj, method, ok, **extra):
        return {"object": obj, "view": "left", "yaw": "yaw_000", "method": method, "success": ok,
                "stage": None if ok else "lift", "reason": None if ok else "dropped_during_lift",
                "t_completion": 1.0, "t_grasp_evaluation": 2.0, "t_total": 20.0, **extra}

    own = [row("bottle", m, ok, object_source="mesh", object_mass_kg=0.3, mass_source="sidecar")
           for m, ok in (("sn", True), ("oracle", False))]
    own.append(row("plain", "sn", False, object_source="mesh", object_mass_kg=0.1, mass_source="density"))
    s = trials.summarize(own)
    assert s["objects"]["bottle"] == {"source": "mesh", "mass_kg": 0.3, "mass_source": "sidecar",
                                      "methods": {"sn": [1, 1], "oracle": [0, 1]}}
    trials.write_outputs(tmp_path / "own", own, s)
    md = (tmp_path / "own" / "table.md").read_text()
    assert md.startswith("## E3's protocol on your own objects") and "YCB objects" not in md
    assert "Per object, your own objects (--meshes):" in md
    assert "| bottle | 0.300 | sidecar | 1/1 | 0/1 |" in md and "| plain | 0.100 | density | 0/1 | – |" in md
    assert trials._label("plain", "mesh") == "plain" and trials._label("025_mug", "ycb") == "mug"
    ycb = [row("025_mug", "usn", True, object_mass_kg=0.118, mass_source="published")]   # an older row
    trials.write_outputs(tmp_path / "ycb", ycb, trials.summarize(ycb))
    md = (tmp_path / "ycb" / "table.md").read_text()
    assert md.startswith("## E3: trials in Drake (Table III)") and "Per object, YCB objects:" in md
    assert "own objects" not in md


def test_the_shipped_unseen_set_is_regenerated_bit_for_bit(tmp_path):
    """models/objects/unseen is what ``unseen_set`` writes; each object is of a holdout-only family
    at a holdout seed (unseen by the split rule), 4-25 cm, small, with a realistic sidecar mass."""
    from usn_drake.data import catalog, unseen_set
    from usn_drake.data.trial_meshes import mesh_objects
    from usn_drake.data.user_meshes import find_mesh_files

    written = unseen_set.write_unseen_set(tmp_path)
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == sorted(p.name for p in UNSEEN.iterdir()) and len(written) == 6
    for name in files:
        assert (tmp_path / name).read_bytes() == (UNSEEN / name).read_bytes(), name
    for w in written:
        assert catalog.is_holdout(f"proc_{w.obj.family}_{w.obj.seed}")
        assert w.obj.seed >= 1_000_000 and w.obj.family in ("spray_bottle", "bracket", "t_profile", "shampoo")
        assert 4 <= max(*w.footprint_cm, w.height_cm) <= 25 and w.file_bytes < 300_000
    meshes = mesh_objects(find_mesh_files(str(UNSEEN), "--meshes"))
    assert len(meshes) == 6 and all(m.mass_source == "sidecar" and 0.03 < m.mass_kg < 1.0 for m in meshes)


@pytest.mark.slow
def test_trials_on_own_meshes_end_to_end(tmp_path, capsys):
    """Two real trials, one per box (oracle, left view, the first heading): rows, settings and the
    table; a resumed run after a file changed is refused before any trial."""
    from usn_drake.cli import main

    folder = _boxes(tmp_path / "own")
    out = tmp_path / "e3"
    argv = ["experiment", "trials", "--out", str(out), "--meshes", str(folder), "--methods", "oracle", "--yaws", "1",
            "--limit", "2", "--quiet"]
    assert main(argv) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["items_total"] == 4 and doc["items_stored"] == 2 and not doc["errors"]
    rows = {r["key"]: r for r in map(json.loads, (out / "rows.jsonl").read_text().splitlines())}
    a, b = rows["box_a/left/yaw_000/oracle"], rows["box_b/left/yaw_000/oracle"]
    for r in (a, b):
        assert r["status"] in ("success", "failure") and r["object_source"] == "mesh" and r["t_total"] > 0
    assert (a["mass_source"], a["object_mass_kg"]) == ("sidecar", pytest.approx(0.25))
    assert (b["mass_source"], b["object_mass_kg"]) == ("density", pytest.approx(500.0 * 0.04 * 0.06 * 0.06))
    assert a["mesh_file"] == str(folder / "box_a.obj")
    assert [m["name"] for m in json.loads((out / "config.json").read_text())["meshes"]] == ["box_a", "box_b"]
    md = (out / "table.md").read_text()
    assert "Per object, your own objects (--meshes):" in md and "| box_a | 0.250 | sidecar |" in md
    assert "| box_b | 0.072 | density |" in md and (out / "per_object_success.png").exists()
    capsys.readouterr()
    trimesh.creation.box(extents=[0.05, 0.05, 0.08]).export(folder / "box_a.obj")
    assert main(argv) == 2
    assert f"{folder / 'box_a.obj'}: changed since {out} was started" in capsys.readouterr().err
