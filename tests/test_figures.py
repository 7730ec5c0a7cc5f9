"""The PNG figures are readable: every text inside the figure, no two texts overlapping,
the collision a red bar to minus its penetration depth, the device drawn among the
spans (tests of service/report/figures.py on CoGiRo × the stabilizer, exact mode)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from cablespan.geometry.model.robot import robot_from_dict
from cablespan.geometry.model.workspace import workspace_from_dict
from cablespan.geometry.options import DeviceLimits, VerifyOptions
from cablespan.geometry.spans.span_set import compute_spans
from cablespan.service.documents import (
    SpansInput,
    VerifyInput,
    default_device_dict,
    default_device_mesh,
    default_robot_dict,
    parse_device,
)
from cablespan.service.report.figures import (
    HIGHLIGHT,
    VERDICT_COLOURS,
    clearance_plot,
    spans_plot,
)
from cablespan.service.usecases import verification_report
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.text import Text
from support.pixels import png_pixels

# Each figure is drawn from an exact-mode verification of the stabilizer.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def case():
    data = default_robot_dict()
    robot = robot_from_dict(data)
    workspace = workspace_from_dict(data["default_workspace"])
    entry = parse_device(default_device_dict(), default_device_mesh, DeviceLimits(), "device")
    inp = VerifyInput(SpansInput(robot, workspace), (entry,), VerifyOptions(), mode="exact")
    report = verification_report(inp)
    return robot, workspace, entry, report


def text_boxes(fig) -> list[tuple[str, np.ndarray]]:
    """(text, [x0, y0, x1, y1] in pixels) of every visible, non-empty text artist."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    # Tick labels of ticks outside the view are kept by matplotlib but not drawn.
    hidden = set()
    for ax in fig.axes:
        for axis, (lo, hi) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            lo, hi = min(lo, hi), max(lo, hi)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - 1e-9 * (hi - lo) <= tick.get_loc() <= hi + 1e-9 * (hi - lo):
                    hidden.update({id(tick.label1), id(tick.label2)})
    out = []
    for artist in fig.findobj(Text):
        if not artist.get_visible() or not artist.get_text().strip() or id(artist) in hidden:
            continue
        box = artist.get_window_extent(renderer)
        out.append((artist.get_text(), np.array([box.x0, box.y0, box.x1, box.y1])))
    return out


def assert_readable(fig) -> None:
    width, height = fig.bbox.width, fig.bbox.height
    boxes = text_boxes(fig)
    assert len(boxes) > 5
    for text, (x0, y0, x1, y1) in boxes:
        assert x0 >= 0 and y0 >= 0 and x1 <= width and y1 <= height, f"{text!r} is cut"
    for (ta, a), (tb, b) in itertools.combinations(boxes, 2):
        overlap = (
            min(a[2], b[2]) - max(a[0], b[0]) > 0.5 and min(a[3], b[3]) - max(a[1], b[1]) > 0.5
        )
        assert not overlap, f"{ta!r} overlaps {tb!r}"


def test_clearance_chart_is_sorted_and_shows_the_collision_as_its_depth(case) -> None:
    _, _, _, report = case
    fig = clearance_plot(report)
    assert_readable(fig)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_yticklabels()]
    # The collision is the top row; then ascending lower bounds of the clear pairs.
    assert labels[0] == "8 × arm_z"
    hit = next(r for r in report["results"] if r["verdict"] == "collision")
    depth_mm = hit["penetration"]["depth_m"] * 1e3
    bars = ax.patches
    top = max(bars, key=lambda b: b.get_y())
    assert to_rgb(top.get_facecolor()) == pytest.approx(to_rgb(VERDICT_COLOURS["collision"]))
    assert top.get_width() == pytest.approx(-depth_mm, rel=1e-12)
    texts = [t.get_text() for t in ax.texts]
    assert f"penetration {depth_mm:.1f} mm" in texts
    clear = sorted(r["lower_m"] * 1e3 for r in report["results"] if r["verdict"] == "clear")
    widths = [b.get_width() for b in sorted(bars, key=lambda b: -b.get_y())]
    shown_clear = [w for w, r in zip(widths, sorted_rows(report), strict=True) if r == "clear"]
    assert shown_clear == pytest.approx(clear, rel=1e-12)
    assert ax.get_xlabel().startswith("certified clearance (mm")


def sorted_rows(report) -> list[str]:
    """Verdicts in the order severity gives them, written here independently."""
    order = {"collision": 0, "contact": 1, "undecided": 2, "uncertified": 3, "clear": 4}
    rows = sorted(
        report["results"],
        key=lambda r: (
            order[r["verdict"]],
            -(r["penetration"] or {}).get("depth_m", 0.0)
            if r["verdict"] == "collision"
            else r["lower_m"],
        ),
    )
    return [r["verdict"] for r in rows]


def test_spans_figure_draws_the_device_among_the_spans(case) -> None:
    robot, workspace, entry, report = case
    spans = compute_spans(robot, workspace).to_dict()
    sweep = entry.sweep
    config = np.array([report["results"][-1]["witness"]["config"][n] for n in sweep.names])
    tfs = sweep.link_transforms(config[None])[0]
    links = [
        (lk.name, lk.vertices @ tfs[k][:3, :3].T + tfs[k][:3, 3], lk.triangles)
        for k, lk in enumerate(sweep.device.links)
    ]
    fig = spans_plot(spans, robot.platform_anchors, links, ("8", "arm_z"))
    assert_readable(fig)
    assert [ax.get_title() for ax in fig.axes] == ["top view", "front view", "side view"]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())[..., :3].astype(int)
    hot = np.round(np.array(to_rgb(HIGHLIGHT)) * 255).astype(int)
    # The highlighted link (magenta, opaque) is drawn in every view.
    for ax in fig.axes:
        x0, y0, x1, y1 = ax.bbox.extents
        h = pixels.shape[0]
        region = pixels[int(h - y1) : int(h - y0), int(x0) : int(x1)]
        assert np.all(np.abs(region - hot) <= 8, axis=-1).sum() > 20
    # Without the device the views frame the whole spans and no magenta appears.
    bare = spans_plot(spans, robot.platform_anchors)
    assert_readable(bare)
    lo = np.min([np.min(s["vertices"], axis=0) for s in spans["spans"]], axis=0)
    assert bare.axes[0].get_xlim()[0] == pytest.approx(lo[0])
    assert fig.axes[0].get_xlim()[0] > lo[0]


def test_png_bytes_are_deterministic(case) -> None:
    from cablespan.service.report.figures import clearance_figure

    _, _, _, report = case
    data = clearance_figure(report)
    assert data == clearance_figure(report)
    assert png_pixels(data).shape[0] > 300
