"""The render's stats line, as Cycles writes it: Remaining time from the
measured rate, and no error figure before the noise has been measured."""

import re

import pytest

from bscenes import cornell


def test_remaining_time_is_the_rest_at_the_measured_rate():
    from addon.engine import remaining_time
    assert remaining_time(3.0, 0.25) == pytest.approx(9.0)
    assert remaining_time(3.0, 1.0) == 0.0
    assert remaining_time(3.0, None) is None and remaining_time(3.0, 0.0) is None
    assert remaining_time(3.0, 0.25, time_limit=5.0) == pytest.approx(2.0)  # the limit comes first
    assert remaining_time(1.0, 0.0, time_limit=5.0) == pytest.approx(4.0)
    assert remaining_time(1.0, None, time_limit=5.0) is None


@pytest.mark.parametrize("time_limit", [0.0, 60.0])
def test_stats_line_shows_remaining_and_never_an_infinite_error(bpy_kajiya, cornell_blend, monkeypatch, time_limit):
    bpy = bpy_kajiya
    from addon.engine import KajiyaRenderEngine
    lines = []
    original = KajiyaRenderEngine._stats_line

    def recording(self, *args, **kwargs):
        line = original(self, *args, **kwargs)
        lines.append(line)
        return line
    monkeypatch.setattr(KajiyaRenderEngine, "_stats_line", recording)
    scene = cornell(bpy, cornell_blend, 48, 32)
    scene.kajiya.tile_size = 16
    scene.kajiya.time_limit = time_limit
    assert "FINISHED" in bpy.ops.render.render(write_still=False)
    assert len(lines) > 2
    assert not any("inf" in line.lower() or "nan" in line.lower() for line in lines), lines
    during, final = lines[:-1], lines[-1]
    assert all("Remaining" in line for line in during), during
    assert "Remaining" not in final and "Error" in final
    for line in during:
        m, s = re.search(r"Remaining (\d+):(\d+\.\d+)", line).groups()
        left = 60 * int(m) + float(s)
        assert left >= 0.0 and (time_limit == 0 or left <= time_limit)
