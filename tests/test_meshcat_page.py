"""Planning drawings in Meshcat, and saved Meshcat pages checked in headless Chromium."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from usn_drake.app import meshcat_views as mv
from usn_drake.benchmarks import page_check
from usn_drake.benchmarks.page_check import PageCheckError, chromium_path, scene_is_drawn, screenshot_page

REPO = Path(__file__).resolve().parents[1]

needs_chromium = pytest.mark.skipif(chromium_path() is None,
                                    reason="no /usr/bin/chromium: `bash .ci/setup.sh` installs it")


@pytest.fixture(scope="module")
def meshcat_factory():
    from pydrake.geometry import Meshcat

    made = []

    def make():
        made.append(Meshcat())
        return made[-1]

    yield make
    made.clear()


def _planning_scene():
    """A 5 cm sphere at (0.6, 0, 0.1): its front half as the cloud, jittered copies as
    samples, and six palm poses around it aiming at the centre."""
    import trimesh

    rng = np.random.default_rng(0)
    c = np.array([0.6, 0.0, 0.1])
    mean = trimesh.creation.icosphere(3, radius=0.05)
    mean.apply_translation(c)
    samples = []
    for _ in range(3):
        s = trimesh.creation.icosphere(2, radius=0.05 * (1 + 0.1 * rng.standard_normal()))
        s.apply_translation(c + 0.01 * rng.standard_normal(3))
        samples.append(s)
    points = mean.sample(3000, seed=1)
    points = points[points[:, 0] < c[0]]
    X = []
    for k in range(6):
        z = -np.array([np.cos(k), np.sin(k), -0.3])
        z /= np.linalg.norm(z)
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.c_[x, np.cross(z, x), z]
        T[:3, 3] = c - 0.07 * z
        X.append(T)
    return points, mean, samples, np.array(X), np.linspace(0.0, 1.0, 6)


def _draw_all(meshcat):
    points, mean, samples, X, scores = _planning_scene()
    mv.draw_cloud(meshcat, points)
    mv.draw_shapes(meshcat, mean, samples)
    mv.draw_grasps(meshcat, X, scores, chosen=5)
    mv.frame_camera(meshcat, points)


def _save_page(meshcat, path: Path) -> Path:
    path.write_text(meshcat.StaticHtml())
    return path


def _shoot(meshcat, tmp_path: Path, name: str, caplog) -> tuple[bool, dict]:
    """Save ``meshcat``'s page, screenshot it and judge it. Also checks that Chromium's GPU
    process came up first time: its failing at start-up was what made screenshots stall."""
    with caplog.at_level(logging.WARNING, logger=page_check.__name__):
        png = screenshot_page(_save_page(meshcat, tmp_path / f"{name}.html"), tmp_path / f"{name}.png")
    assert not [r for r in caplog.records if "GPU process" in r.getMessage()], caplog.text
    return scene_is_drawn(png)


def test_draw_functions_fill_the_planning_layer(meshcat_factory):
    from pydrake.geometry import Sphere

    meshcat = meshcat_factory()
    points, mean, samples, X, scores = _planning_scene()
    assert mv.draw_cloud(meshcat, points) == "planning/cloud"
    paths = mv.draw_shapes(meshcat, mean, samples)
    assert paths[-1] == "planning/shapes/mean" and len(paths) == len(samples) + 1
    grasps = mv.draw_grasps(meshcat, X, scores, chosen=2)
    assert grasps == [f"planning/grasps/{k:03d}" for k in range(len(X))]
    for p in paths + grasps + ["planning/cloud", "planning/grasps/002/tip", "planning/grasps/002/spread"]:
        assert meshcat.HasPath(p), p
    # Redrawing with fewer leaves no stale ones.
    mv.draw_shapes(meshcat, None, samples[:1])
    assert meshcat.HasPath("planning/shapes/samples/00") and not meshcat.HasPath("planning/shapes/samples/01")
    assert not meshcat.HasPath("planning/shapes/mean")
    mv.draw_grasps(meshcat, X[:2], scores[:2])
    assert not meshcat.HasPath("planning/grasps/002")
    meshcat.SetObject("visualizer/keep", Sphere(0.01))
    mv.clear_planning(meshcat)
    assert not meshcat.HasPath("planning/cloud") and meshcat.HasPath("visualizer/keep")
    with pytest.raises(ValueError, match="scores"):
        mv.draw_grasps(meshcat, X, scores[:3])
    with pytest.raises(ValueError, match="chosen"):
        mv.draw_grasps(meshcat, X, scores, chosen=len(X))
    with pytest.raises(ValueError, match="after"):
        mv.show_planning_in_recording(meshcat, shown_from=1.0, hidden_from=0.5)


def test_score_colours_put_the_best_at_the_bright_end():
    import matplotlib

    c = mv.score_colours(np.array([0.2, 0.9, 0.5, np.nan]))
    top, bottom = matplotlib.colormaps["viridis"](1.0), matplotlib.colormaps["viridis"](0.0)
    assert np.allclose(c[1], top) and np.allclose(c[0], bottom)
    assert np.allclose(c[3], [0.5, 0.5, 0.5, 1.0])
    assert np.allclose(mv.score_colours(np.array([3.0, 3.0])), top)


@needs_chromium
def test_recorded_planning_page_is_drawn(tmp_path, meshcat_factory, caplog):
    """Objects set while recording are in the saved page, and Chromium draws them."""
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform

    meshcat = meshcat_factory()
    meshcat.StartRecording(set_visualizations_while_recording=True)
    meshcat.SetObject("visualizer/marker", Box(0.01, 0.01, 0.01), Rgba(0.5, 0.5, 0.5, 1.0))
    for k in range(9):
        meshcat.SetTransform("visualizer/marker", RigidTransform([2.0, 0.0, 0.01 * k]), time_in_recording=k / 8)
    _draw_all(meshcat)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    drawn, m = _shoot(meshcat, tmp_path, "planning", caplog)
    assert drawn, m
    assert m["solid_fraction"] > 10 * m["min_fraction"], m  # measured 1.33e-2 against 5e-4


@needs_chromium
@pytest.mark.parametrize("case", ["empty", "planning hidden"])
def test_a_page_without_a_scene_is_not_drawn(tmp_path, meshcat_factory, case, caplog):
    """The check that can fail: an empty Meshcat (gradient, grid, axes only) and the
    planning layer hidden (framed close, so the grid and triad fill the view)."""
    meshcat = meshcat_factory()
    if case == "planning hidden":
        _draw_all(meshcat)
        mv.set_planning_visible(meshcat, False)
    drawn, m = _shoot(meshcat, tmp_path, "page", caplog)
    assert not drawn, m
    assert m["distinct_colours"] > 100, m  # WebGL ran: Meshcat's gradient, not a blank white page


@needs_chromium
def test_hidden_keyframe_applies_in_the_page(tmp_path, meshcat_factory, caplog):
    """show_planning_in_recording's keyframes reach the page (full /drake/... path): with
    the animation clamped at its end the planning layer is gone from the last frame."""
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform

    meshcat = meshcat_factory()
    meshcat.StartRecording()
    _draw_all(meshcat)
    meshcat.SetObject("visualizer/marker", Box(0.01, 0.01, 0.01))
    for t in (0.0, 1.0):  # a recording 1 s long
        meshcat.SetTransform("visualizer/marker", RigidTransform([2.0, 0.0, t]), time_in_recording=t)
    meshcat.StopRecording()
    meshcat.get_mutable_recording().set_clamp_when_finished(True)
    mv.show_planning_in_recording(meshcat, shown_from=0.0, hidden_from=0.5)
    meshcat.PublishRecording()
    drawn, m = _shoot(meshcat, tmp_path, "hide", caplog)
    assert not drawn, m


def test_screenshot_errors_are_clear(tmp_path, monkeypatch):
    if chromium_path() is not None:
        with pytest.raises(PageCheckError, match="no such page"):
            screenshot_page(tmp_path / "missing.html", tmp_path / "x.png")
    monkeypatch.setattr("usn_drake.benchmarks.page_check.chromium_path", lambda: None)
    (tmp_path / "p.html").write_text("<html></html>")
    with pytest.raises(PageCheckError, match="setup.sh"):
        screenshot_page(tmp_path / "p.html", tmp_path / "x.png")


def test_a_stalled_screenshot_is_retried_once(tmp_path, monkeypatch):
    """No browser: a first run past its (shorter) limit is retried once with the longer one;
    two failures raise with both; attempts=1 does not retry."""
    html = tmp_path / "p.html"
    html.write_text("<html></html>")
    monkeypatch.setattr(page_check, "chromium_path", lambda: "/bin/true")
    limits = []

    def once(exe, page, png, size, budget_ms, timeout_s, fail=1):
        limits.append(timeout_s)
        if len(limits) <= fail:
            raise PageCheckError(f"chromium ran past {timeout_s:.0f} s on {page}")
        png.write_bytes(b"png")

    monkeypatch.setattr(page_check, "_screenshot_once", once)
    assert screenshot_page(html, tmp_path / "a.png") == (tmp_path / "a.png").resolve()
    assert limits == [page_check.FIRST_TIMEOUT_S, page_check.RETRY_TIMEOUT_S]
    assert page_check.FIRST_TIMEOUT_S + page_check.RETRY_TIMEOUT_S <= 120
    limits.clear()
    monkeypatch.setattr(page_check, "_screenshot_once", lambda *a: once(*a, fail=2))
    first, retry = page_check.FIRST_TIMEOUT_S, page_check.RETRY_TIMEOUT_S
    both = rf"(?s)attempt 1: .*past {first:.0f} s.*attempt 2: .*past {retry:.0f} s"
    with pytest.raises(PageCheckError, match=both):
        screenshot_page(html, tmp_path / "b.png")
    limits.clear()
    with pytest.raises(PageCheckError, match="attempt 1"):
        screenshot_page(html, tmp_path / "c.png", attempts=1)
    assert limits == [page_check.FIRST_TIMEOUT_S]
    assert "--use-gl=swiftshader" not in page_check._FLAGS and "--use-angle=swiftshader" in page_check._FLAGS


def test_scene_is_drawn_on_synthetic_pictures(tmp_path):
    """No browser: a smooth gradient with 1-px lines is background; a solid block is a scene."""
    from PIL import Image

    H, W = 400, 640
    y = np.linspace(210, 100, H)[:, None, None] * np.ones((1, W, 1))
    img = np.concatenate([y, y, y + 10], axis=2)
    img[::20, :, :] -= 30  # grid lines
    img[50:200, 300, :] = [40, 80, 220]  # an axis
    bg = tmp_path / "bg.png"
    Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(bg)
    assert not scene_is_drawn(bg)[0]
    img[200:260, 280:360, :] = [240, 240, 240]  # a white 60 x 80 px object
    obj = tmp_path / "obj.png"
    Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(obj)
    drawn, m = scene_is_drawn(obj)
    assert drawn and 0.8 < m["solid_pixels"] / (60 * 80) <= 1.0, m
    white = tmp_path / "white.png"
    Image.fromarray(np.full((H, W, 3), 255, np.uint8)).save(white)
    drawn, m = scene_is_drawn(white)
    assert not drawn and m["distinct_colours"] == 1


@needs_chromium
@pytest.mark.slow
def test_station_page_from_the_cli_is_drawn(tmp_path, caplog):
    from usn_drake.cli import main

    html = tmp_path / "x.html"
    assert main(["run", str(REPO / "scenarios" / "default.yaml"), "--until", "perception",
                 "--out", str(tmp_path / "run"), "--html", str(html)]) == 0
    with caplog.at_level(logging.WARNING, logger=page_check.__name__):
        png = screenshot_page(html, tmp_path / "x.png")
    assert "GPU process" not in caplog.text, caplog.text
    drawn, m = scene_is_drawn(png)
    assert drawn, m
    assert m["solid_fraction"] > 10 * m["min_fraction"], m  # measured 1.26e-2 against 5e-4


def test_sampled_shapes_are_drawn_decimated_and_the_mean_whole():
    import trimesh

    from usn_drake.app.meshcat_views import SAMPLE_DISPLAY_FACES, display_mesh

    fine = trimesh.creation.icosphere(subdivisions=5, radius=0.05)       # 20,480 faces
    coarse = display_mesh(fine)
    assert len(fine.faces) > 4 * SAMPLE_DISPLAY_FACES and 0.8 * SAMPLE_DISPLAY_FACES <= len(coarse.faces) \
        <= SAMPLE_DISPLAY_FACES
    np.testing.assert_allclose(coarse.bounds, fine.bounds, atol=0.003)  # the same shape, fewer faces
    small = trimesh.creation.box([0.1, 0.1, 0.1])
    assert display_mesh(small) is small


def test_the_station_draws_contact_forces_once_at_the_grasp_scale(meshcat_factory, default_scenario):
    """Drake's own contact visualizer (10 N a metre) is replaced by one at 1000 N a metre, not
    added beside it; without publish_contacts there is none."""
    import copy
    import dataclasses

    from pydrake.multibody.meshcat import ContactVisualizer

    from usn_drake.station.builder import CONTACT_NEWTONS_PER_METRE, build_station

    from conftest import DEFAULT_SCENARIO

    def contact_visualizers(scenario):
        station = build_station(scenario, DEFAULT_SCENARIO, meshcat=meshcat_factory())
        return [s for s in station.diagram.GetSystems() if isinstance(s, ContactVisualizer)]

    assert CONTACT_NEWTONS_PER_METRE == 1000.0
    assert len(contact_visualizers(default_scenario)) == 1
    quiet = copy.copy(default_scenario.visualization)
    quiet.publish_contacts = False
    assert contact_visualizers(dataclasses.replace(default_scenario, visualization=quiet)) == []


def test_the_mean_shape_is_coloured_where_the_samples_disagree(meshcat_factory):
    """Two samples agree on a box's left half and split on its right: the right half's vertices
    are the brighter, and the mean shape is drawn with those colours."""
    import trimesh

    from usn_drake.app.meshcat_views import disagreement_colours, draw_shapes, vertex_disagreement
    from usn_drake.geometry.grids import GridFrame

    frame = GridFrame(np.zeros(3), np.eye(3), 0.01, 20)
    a = np.zeros((20, 20, 20))
    a[4:16, 4:16, 4:16] = 1.0
    b = a.copy()
    b[10:16] = 0.0                                    # the second sample has no right half
    box = trimesh.creation.box([0.10, 0.10, 0.10]).apply_translation([0.10, 0.10, 0.10])   # inside both
    box = box.subdivide().subdivide()
    d = vertex_disagreement(box.vertices, np.stack([a.reshape(-1), b.reshape(-1)]), frame)
    right, left = box.vertices[:, 0] > 0.13, box.vertices[:, 0] < 0.09
    assert d[right].min() > 0.2 and d[left].max() < 0.05
    colours = disagreement_colours(d)
    assert colours.shape == (len(box.vertices), 3)
    assert colours[right].sum(axis=1).min() > colours[left].sum(axis=1).max()
    meshcat = meshcat_factory()
    paths = draw_shapes(meshcat, box, [], disagreement=d)
    assert paths == ["planning/shapes/mean"] and meshcat.HasPath("planning/shapes/mean")
