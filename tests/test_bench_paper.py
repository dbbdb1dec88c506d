"""``python -m planner.bench paper --quick``: the report is complete, and says what really ran."""
from __future__ import annotations

import json
import re

import pytest

from planner.bench.paper import main

pytestmark = pytest.mark.slow  # flights / reports of seconds each

SECTIONS = ["Headline", "Table 1", "Table 2", "Table 3", "Figure 9", "Figure 10", "Figure 11", "Figure 12",
            "Figure 13", "Public maps", "Every run"]


def test_quick_report(tmp_path, capsys):
    assert main(["--quick", "--out", str(tmp_path)]) == 0
    progress = capsys.readouterr().out
    report = (tmp_path / "BENCHMARKS.md").read_text()
    data = json.loads((tmp_path / "results.json").read_text())
    rows = data["rows"]
    for heading in SECTIONS:
        assert re.search(rf"^## {heading}", report, re.M), heading
    assert data["meta"]["command"].startswith("python -m planner.bench paper --quick")
    assert {r["planner"] for r in rows} == {"pbs", "lns", "cbs", "cbs-mp", "lrcg"}
    # every run is in the rows and in the progress; a solved run is a verified one; no run crashed
    assert len(re.findall(r"^\[\s*\d+/\s*\d+", progress, re.M)) == len(rows)
    assert all(r["status"] in ("solved", "timeout", "no_solution", "invalid") for r in rows), \
        [r.get("message") for r in rows if r["status"] == "error"]
    assert all(r["verified"] for r in rows if r["status"] == "solved")
    # the run counts of the report add up to the rows
    counted = sum(int(m.group(1)) for m in re.finditer(r"^\| \S+ \| [A-Z-]+ \| (\d+) \|", report, re.M))
    assert counted == len(rows)
    # the LRCG rows of Table 2 are the solved runs' own numbers
    lrcg = next(r for r in rows if r["section"] == "table" and r["planner"] == "lrcg" and r["task"] == "2-UAV")
    assert f"{lrcg['planning_time_s']:.3f}" in report and f"{lrcg['total_path_time_s']:.2f}" in report
    # a table run is the median of three runs, or fewer when one did not solve: the repeats stop there
    for r in (r for r in rows if r["section"] == "table"):
        times, statuses = r["planning_times_s"], r["statuses"]
        assert len(times) == len(statuses) == (3 if set(statuses) == {"solved"} else statuses.index(
            next(x for x in statuses if x != "solved")) + 1), (r["planner"], r["task"], statuses)
        assert r["planning_time_s"] == sorted(times)[(len(times) - 1) // 2]
    # every picture the report shows exists and is a PNG
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert any("fig9" in i for i in images) and any("fig13" in i for i in images)
    for image in images:
        assert (tmp_path / image).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", image
