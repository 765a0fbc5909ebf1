"""The query sheet and the strips lay out real names and labels: table
cells do not overlap one another or the poses, names are not cut, joint names do not overlap."""

import pytest

pytest.importorskip("matplotlib")

from engine import synthetic  # noqa: E402
from engine.render import SheetRow, StickMotion, query_sheet_figure, strip_figure  # noqa: E402


def stick(kind, seed, name, label):
    s = StickMotion.from_motion(synthetic.generate(kind, seed))
    s.name, s.label = name, label
    return s


def overlapping(boxes):
    return [(a, b) for i, (a, x) in enumerate(boxes) for b, y in boxes[i + 1:] if x.overlaps(y)]


def test_sheet_cells_with_long_names_and_labels_do_not_overlap():
    query = stick("walk", 1, "dataset-1_walk-back_normal_001", "walk-back")
    hits = [SheetRow(1, 12, 123.456, stick("walk", 2, "dataset-1_walk-back_normal_002", "walk-back")),
            SheetRow(2, 134, 1234.5678, stick("run", 3, "dataset-1_walk-left_exhausted_014", "walk-left")),
            SheetRow(3, 7, 98765.43, stick("kick", 4, "dataset-2_kick-high_angry-long_033", "kick-high-angry"))]
    fig, picture = query_sheet_figure(query, hits, caption="query dataset-1_walk-back_normal_001", total_hits=9,
                                      query_id=1)
    fig.draw_without_rendering()
    strips = [ax.get_window_extent() for ax in fig.axes]
    cells = {}
    for text in fig.texts:
        gid = text.get_gid() or ""
        if gid.startswith("cell:"):
            _, row, column = gid.split(":")
            cells.setdefault(int(row), []).append((text.get_text(), text.get_window_extent()))
    assert sorted(cells) == [0, 1, 2, 3]
    for row, boxes in cells.items():
        assert not overlapping(boxes), (row, overlapping(boxes))
        assert all(box.x1 < strips[row].x0 for _, box in boxes), row  # the table ends before the poses
        assert all(box.x0 >= 0 and box.x1 <= picture.width_px for _, box in boxes)
    shown = [text for boxes in cells.values() for text, _ in boxes]
    assert "dataset-2_kick-high_angry-long_033" in shown and "kick-high-angry" in shown  # nothing cut


def test_joint_names_of_a_strip_do_not_overlap():
    fig, _ = strip_figure(stick("walk", 1, "dataset-1_walk-back_normal_001", "walk-back"), names=True)
    fig.draw_without_rendering()
    names = [(t.get_text(), t.get_window_extent()) for t in fig.axes[0].texts
             if (t.get_gid() or "").startswith("joint-name:")]
    assert len(names) == 21
    assert not overlapping(names)
