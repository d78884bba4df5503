"""Check a saved Meshcat page (``Meshcat.StaticHtml()``) in headless Chromium.

``screenshot_page`` renders the page with Debian's ``chromium`` (installed by
``.ci/setup.sh``) in software WebGL (SwiftShader); ``scene_is_drawn`` decides
from the pixels whether a 3D scene is in the picture or only Meshcat's empty
canvas.

What an empty Meshcat page looks like (1280 x 800, default camera): a smooth
grey-lavender gradient (sky ~(209,209,220) at the top, ground ~(102,102,110)
at the bottom, a darker soft blob low in the middle), a grid of 1-px grey
lines, the 1-2 px red/green/blue axis triad, and the black "Open Controls"
bar top right. If WebGL or the page's script fails, the picture is plain
white. Neither the gradient nor the distinct-colour count separates an empty
page from a drawn one (empty: 663 distinct colours, the station: 1973, a lone
box: 775; the dominant colour covers well under 5% of an empty page), so the
test is structural:

1. fit the smooth background: a robust (trimmed) 2-D polynomial of degree 4
   per channel to 8 x 8-pixel block medians;
2. foreground = pixels more than ``threshold`` (40) grey levels from that
   fit in some channel, the controls bar masked out;
3. a 5 x 5 binary opening removes thin structure (grid lines, axis triad,
   text, far-away point clouds);
4. components thinner than ``min_thickness`` (12 px: area / longest bbox
   side) are dropped: the grid's lines crowd into a band near the horizon
   that survives the opening (thickness 5.0-7.0 px measured);
5. drawn = the remaining "solid" pixels cover at least ``min_fraction``
   (5e-4, ~510 px of 1280 x 800) of the picture.

Measured here (Chromium 156, SwiftShader; solid fraction at 1280 x 800 and
800 x 600; the opened fraction of step 3 in brackets):

- empty Meshcat: 0 and 0 (0 and 0);
- the planning layer hidden, camera framed close so the grid band and triad
  fill the view: 0 and 0 (2.4e-3 and 7.0e-3);
- WebGL off (a plain white page): 0;
- a lone 0.3 m box at the origin, default camera: 3.1e-3;
- the default station after perception (``run --until perception --html``,
  robot ~230 px tall at the default camera): 1.26e-2 and 1.58e-2, mostly
  in one component 47 (41) px thick;
- cloud, shapes and grasps framed with ``meshcat_views.frame_camera``:
  1.33e-2 and 1.45e-2 (the mean shape 55-77 px thick).

So a drawn page clears ``min_fraction`` 25x, and the thickest leftover of an
empty one (7 px) is well under ``min_thickness``. A planning layer alone seen from
Meshcat's default camera (a 0.1 m object 5 m away: 237 solid px, 2.3e-4) or
from 7 m is judged not drawn: frame the camera for such pages.

Wall time of ``screenshot_page`` on this 2-core machine: 1.2-2 s per page
with no load; with two busy loops and other work running, 2.3-11.7 s for
the 2-4 MB pages (median ~4.5 s) and 7-19 s for a 20 MB full-trial
recording (see ``screenshot_page`` for the stall that the flags fix and the
retry); ``scene_is_drawn`` takes ~0.2 s.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

CHROMIUM = "/usr/bin/chromium"

_log = logging.getLogger(__name__)

# Meshcat's "Open Controls" bar: top right, 245 x 20 px at any window size.
_CONTROLS_H, _CONTROLS_W = 24, 260


class PageCheckError(RuntimeError):
    """Chromium is missing, failed, timed out or wrote no screenshot (``benchmarks.page_check``)."""


def chromium_path() -> str | None:
    """``$CHROMIUM``, else /usr/bin/chromium, else ``chromium`` on PATH; None if there is none."""
    for candidate in (os.environ.get("CHROMIUM"), CHROMIUM, shutil.which("chromium")):
        if candidate and os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return candidate
    return None


# The flags of every run. ``--use-angle=swiftshader`` is the one that matters: the older
# ``--use-gl=swiftshader`` names no GL implementation Chromium 156 has, so with it the first
# GPU process exits during initialisation ("Requested GL implementation (gl=none,angle=none)
# not found"), the browser starts another (sometimes two) and falls back to software
# compositing, where each WebGL frame is read back to the renderer ("GPU stall due to
# ReadPixels"); in that mode a page whose animation is playing sometimes never delivers the
# frame the screenshot waits for: every process idle, no picture, until the timeout.
# ``--disable-gpu-rasterization`` (the Debian launcher turns GPU rasterization on) rasterises
# the page's 2-D parts on the CPU and keeps GPU (SwiftShader) compositing: a little faster.
_FLAGS = ("--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
          "--disable-gpu-rasterization", "--hide-scrollbars", "--mute-audio", "--no-first-run",
          "--no-default-browser-check", "--disable-background-networking", "--disable-component-update",
          "--disable-sync", "--disable-extensions", "--disable-dev-shm-usage")

# Limits of screenshot_page's attempts (s): the first, and the one retry (see its docstring).
FIRST_TIMEOUT_S = 45.0
RETRY_TIMEOUT_S = 60.0


def screenshot_page(html: Path, png: Path, size: tuple[int, int] = (1280, 800), budget_ms: int = 15000,
                    timeout_s: float | None = None, attempts: int = 2) -> Path:
    """Render ``html`` in headless Chromium and write a ``size`` (width, height) screenshot to ``png``.

    ``budget_ms`` is Chromium's virtual time budget: page time (loading the
    2-20 MB page, playing its animation) that runs as fast as the CPU allows,
    after which the screenshot is taken; 15 s covers a Meshcat recording's
    load here with room to spare, and costs no more wall time than a short
    one (1000-15000 ms all took 1.2-3 s with no load, 5000 and 15000 ms
    2.6 and 2.4 s median under load).

    Reliability, measured on this 2-core machine with two busy loops and
    other users' work running (load average 5-9), on saved pages of 2.2-4.4 MB
    (empty, planning hidden, recorded planning, hidden keyframe, the station
    after perception) and a 19.7 MB full-trial recording: with the old
    ``--use-gl=swiftshader`` 14 of 165 runs of the small pages stalled (8.5%,
    all of them pages with an animation; 11 of 60 at the heaviest load) and
    10 of 11 of the full trial; the good runs took 1.1-16.7 s (median 4.6 s),
    20.5 s for the full trial. ``--headless=old`` is no different (2 of 12),
    ``--single-process`` always stalls (12 of 12), and software compositing
    stalls even with a GPU process that starts (``--disable-gpu-compositing``:
    2 of 15). With ``_FLAGS``: 0 stalls in 340 runs with GPU compositing
    (small pages 1.6-11.7 s, median 4.2-4.7 s; the full trial 7.3-19.1 s,
    median 11.4 s), 1.2-2 s each with no load; and through this function,
    0 stalls in 32 runs of 4 of those pages (5.4-23.2 s, median 7.6 s).

    As insurance against a stall that the flags do not prevent, a run past
    ``timeout_s`` (default ``FIRST_TIMEOUT_S``, 45 s: twice the slowest good run
    measured) is killed and retried once with ``RETRY_TIMEOUT_S`` (60 s; or
    ``timeout_s`` if longer), so with the defaults a call returns or raises
    within 45 + 60 s (and two kills of a few seconds); a run that exits
    without a picture is retried the same way.
    ``attempts=1`` turns the retry off.

    Raises PageCheckError if Chromium is missing, or every attempt exits
    non-zero, runs past its limit or writes no picture."""
    exe = chromium_path()
    if exe is None:
        raise PageCheckError(f"no chromium at {CHROMIUM} (nor $CHROMIUM, nor on PATH): "
                             "`bash .ci/setup.sh` installs Debian's chromium package")
    html, png = Path(html).resolve(), Path(png).resolve()
    if not html.is_file():
        raise PageCheckError(f"{html}: no such page")
    png.parent.mkdir(parents=True, exist_ok=True)
    first = FIRST_TIMEOUT_S if timeout_s is None else float(timeout_s)
    errors = []
    for attempt in range(max(int(attempts), 1)):
        limit = first if attempt == 0 else max(first, RETRY_TIMEOUT_S)
        try:
            _screenshot_once(exe, html, png, size, budget_ms, limit)
            return png
        except PageCheckError as e:
            errors.append(f"attempt {attempt + 1}: {e}")
            if attempt + 1 < attempts:
                _log.warning("screenshot of %s failed, retrying once: %s", html, e)
    raise PageCheckError("\n".join(errors))


def _screenshot_once(exe: str, html: Path, png: Path, size: tuple[int, int], budget_ms: int,
                     timeout_s: float) -> None:
    """One Chromium run; raises PageCheckError on a non-zero exit, a timeout or no picture."""
    with tempfile.TemporaryDirectory(prefix="usn_drake_chromium_") as profile:
        shot = Path(profile) / "shot.png"
        cmd = [exe, *_FLAGS, f"--user-data-dir={profile}", f"--window-size={int(size[0])},{int(size[1])}",
               f"--virtual-time-budget={int(budget_ms)}", f"--screenshot={shot}", html.as_uri()]
        t = time.perf_counter()
        # Own session, so a timeout can end Chromium's whole process group (its zygote and GPU
        # processes too), not just the launcher.
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        try:
            _, stderr = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            stderr = _kill_group(proc)
            tail = "\n".join(stderr.strip().splitlines()[-4:])
            raise PageCheckError(f"chromium ran past {timeout_s:.0f} s on {html} "
                                 f"(virtual time budget {budget_ms} ms):\n{tail}") from None
        finally:
            _kill_group(proc)  # leftovers of a finished run (a stray renderer)
        wall = time.perf_counter() - t
        if "Exiting GPU process due to errors during initialization" in (stderr or ""):
            _log.warning("chromium's GPU process failed to start (%s): the screenshot may be slow or stall", exe)
        if proc.returncode != 0 or not shot.is_file() or shot.stat().st_size == 0:
            tail = "\n".join((stderr or "").strip().splitlines()[-8:])
            raise PageCheckError(f"chromium exited {proc.returncode} after {wall:.1f} s without a screenshot "
                                 f"of {html}:\n{tail}")
        shutil.move(str(shot), png)


def _kill_group(proc: subprocess.Popen) -> str:
    """SIGKILL ``proc``'s process group; returns what is left of its stderr."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        return proc.communicate(timeout=5)[1] or ""
    except (subprocess.TimeoutExpired, ValueError):
        return ""


def _background_fit(img: np.ndarray, block: int = 8, degree: int = 4, rounds: int = 4) -> np.ndarray:
    """A smooth background for ``img`` (H x W x 3 float): a degree-``degree`` 2-D
    polynomial per channel fitted to block medians, refitted ``rounds`` times
    without the blocks it explains badly (objects, lines)."""
    H, W, _ = img.shape
    h, w = max(H // block, 1), max(W // block, 1)
    by, bx = H // h, W // w
    blocks = img[:h * by, :w * bx].reshape(h, by, w, bx, 3).transpose(0, 2, 1, 3, 4).reshape(h * w, by * bx, 3)
    target = np.median(blocks, axis=1)
    terms = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]

    def design(y, x):
        return np.stack([y ** i * x ** j for i, j in terms], axis=-1)

    yc = ((np.arange(h) + 0.5) * by) / H * 2 - 1
    xc = ((np.arange(w) + 0.5) * bx) / W * 2 - 1
    A = design(*np.meshgrid(yc, xc, indexing="ij")).reshape(h * w, -1)
    keep = np.ones(h * w, bool)
    coef = None
    for _ in range(rounds):
        coef, *_ = np.linalg.lstsq(A[keep], target[keep], rcond=None)
        err = np.abs(A @ coef - target).max(axis=1)
        new_keep = err < max(3 * 1.4826 * np.median(err[keep]), 6.0)
        if new_keep.sum() < len(terms) * 4:
            break
        keep = new_keep
    # Evaluate at every pixel separably: sum_ij c_ij y^i x^j = Y C X^T per channel.
    y = (np.arange(H) + 0.5) / H * 2 - 1
    x = (np.arange(W) + 0.5) / W * 2 - 1
    Y = y[:, None] ** np.arange(degree + 1)
    X = x[:, None] ** np.arange(degree + 1)
    out = np.empty((H, W, 3))
    for c in range(3):
        C = np.zeros((degree + 1, degree + 1))
        for (i, j), v in zip(terms, coef[:, c]):
            C[i, j] = v
        out[:, :, c] = Y @ C @ X.T
    return out


def scene_is_drawn(png: Path, threshold: float = 40.0, min_thickness: float = 12.0,
                   min_fraction: float = 5e-4) -> tuple[bool, dict]:
    """Whether the screenshot shows a 3D scene, not an empty (or white) Meshcat canvas.

    See the module docstring for the method and the measured numbers. Returns
    (drawn, measures): ``solid_fraction`` (what is compared with
    ``min_fraction``), ``solid_pixels``, ``components`` (solid regions kept),
    ``foreground_fraction`` (step 2), ``opened_fraction`` (step 3),
    ``distinct_colours``, ``dominant_colour_fraction``, ``size`` and the
    thresholds used."""
    from PIL import Image
    from scipy import ndimage

    with Image.open(png) as im:
        rgb = np.asarray(im.convert("RGB"))
    H, W, _ = rgb.shape
    packed = (rgb[:, :, 0].astype(np.uint32) << 16) | (rgb[:, :, 1].astype(np.uint32) << 8) | rgb[:, :, 2]
    colours, counts = np.unique(packed, return_counts=True)
    img = rgb.astype(np.float64)
    residual = np.abs(img - _background_fit(img)).max(axis=2)
    residual[:_CONTROLS_H, max(W - _CONTROLS_W, 0):] = 0.0
    foreground = residual > threshold
    opened = ndimage.binary_opening(foreground, np.ones((5, 5), bool))
    labels, n = ndimage.label(opened)
    solid = 0
    kept = 0
    if n:
        areas = np.bincount(labels.ravel(), minlength=n + 1)[1:]
        for k, sl in enumerate(ndimage.find_objects(labels)):
            extent = max(sl[0].stop - sl[0].start, sl[1].stop - sl[1].start)
            if areas[k] / extent >= min_thickness:
                solid += int(areas[k])
                kept += 1
    fraction = solid / (H * W)
    measures = {
        "size": [W, H],
        "solid_fraction": fraction,
        "solid_pixels": solid,
        "components": kept,
        "foreground_fraction": float(foreground.mean()),
        "opened_fraction": float(opened.mean()),
        "distinct_colours": int(len(colours)),
        "dominant_colour_fraction": float(counts.max() / packed.size),
        "threshold": threshold,
        "min_thickness": min_thickness,
        "min_fraction": min_fraction,
    }
    return fraction >= min_fraction, measures
